#include "conv_test_util.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "ops/conv_kernels.hpp"
#include "ops/winograd_oc_lanes.hpp"

namespace vkdps::testing {

ConvLayer make_layer(int in_c, int out_c, int taps, bool with_bias, bool with_bn, std::mt19937& rng,
                     ops::ConvKernel kernel) {
  ConvLayer layer;
  float bound = 1.0f / std::sqrt(static_cast<float>(in_c * taps));
  layer.weights = random_values(static_cast<size_t>(out_c) * in_c * taps, rng, -bound, bound);
  if (with_bias) layer.bias = random_values(out_c, rng, -0.5f, 0.5f);
  if (with_bn) {
    layer.scale = random_values(out_c, rng, 0.5f, 1.5f);
    layer.shift = random_values(out_c, rng, -0.5f, 0.5f);
  }
  auto packed =
      ops::pack_conv(in_c, out_c, taps, layer.weights.data(), with_bias ? layer.bias.data() : nullptr,
                     with_bn ? layer.scale.data() : nullptr, with_bn ? layer.shift.data() : nullptr, kernel.layout);
  layer.kernel = kernel;
  layer.packed_weights = upload(packed.weights);
  layer.packed_epilogue = upload(packed.epilogue);
  return layer;
}

reference::Epilogue reference_epilogue(const ConvLayer& layer, ops::Activation act, const float* residual) {
  reference::Epilogue e;
  e.bias = layer.bias.empty() ? nullptr : layer.bias.data();
  e.scale = layer.scale.empty() ? nullptr : layer.scale.data();
  e.shift = layer.shift.empty() ? nullptr : layer.shift.data();
  e.activation = act;
  e.residual = residual;
  return e;
}

std::string kernel_label(const ops::ConvKernel& kernel) { return " [" + ops::kernel_name(kernel) + "]"; }

namespace {

// VKDPS_TEST_CONV_KERNELS: "defaults" where the driver's compiles are slow (the kernels the
// network runs there, not every candidate), "direct" for the direct kernel alone.
std::string kernels_asked() {
  const char* which = std::getenv("VKDPS_TEST_CONV_KERNELS");
  return which != nullptr ? which : "all";
}
bool defaults_only() { return kernels_asked() == "defaults"; }

// The Winograd kernels the table gives this device for DPSNet's 3x3 convs, 2D and 3D.
std::vector<ops::ConvKernel> default_winograd_kernels() {
  const ops::ConvDevice device = ops::conv_device(gpu().device());
  std::vector<ops::ConvKernel> kernels;
  for (const ops::ConvProblem& p :
       {ops::ConvProblem{32, 32, 3, 1, 1, false}, ops::ConvProblem{32, 32, 3, 1, 1, true}}) {
    const ops::ConvKernel k = ops::default_conv_kernel(p, device);
    if (k.layout != ops::ConvLayout::Direct && std::find(kernels.begin(), kernels.end(), k) == kernels.end())
      kernels.push_back(k);
  }
  return kernels;
}

}  // namespace

std::vector<ops::ConvKernel> winograd_kernels() {
  if (kernels_asked() == "direct") return {};
  if (defaults_only()) return default_winograd_kernels();
  std::vector<ops::ConvKernel> kernels{ops::ConvLayout::Winograd2x2};
  if (ops::winograd_oc_lanes_supported(gpu().device())) {
    kernels.push_back(ops::ConvLayout::WinogradOcLanes4x4);
    kernels.push_back({ops::ConvLayout::WinogradOcLanes4x4, true});
  }
  return kernels;
}

std::vector<ops::ConvKernel> kernels_to_test(bool winograd_possible) {
  std::vector<ops::ConvKernel> kernels{ops::ConvLayout::Direct};
  if (winograd_possible) {
    for (const ops::ConvKernel& kernel : winograd_kernels()) kernels.push_back(kernel);
    if (ops::winograd_oc_lanes_supported(gpu().device()) && kernels_asked() == "all")
      kernels.push_back(ops::ConvLayout::WinogradOcLanes);
  }
  return kernels;
}

std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w) {
  return ops::pack_channels4(planar, batch, c, static_cast<size_t>(h) * w);
}

}  // namespace vkdps::testing
