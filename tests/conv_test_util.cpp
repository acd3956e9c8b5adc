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

// The Winograd kernel the table gives this device for DPSNet's 3x3 2D or 3D convs, if any.
std::vector<ops::ConvKernel> default_winograd_kernels(bool is_3d) {
  const ops::ConvKernel k =
      ops::default_conv_kernel({32, 32, 3, 1, 1, is_3d}, ops::conv_device(gpu().device()));
  if (k.layout == ops::ConvLayout::Direct) return {};
  return {k};
}

// F(4x4) in the oc-lanes kernel, in the variant the table gives this device's lavapipe (the
// other variant on any other device).
ops::ConvKernel default_oc_lanes_4x4() {
  const ops::ConvKernel k = ops::default_conv_kernel({32, 32, 3, 1, 1, false}, ops::conv_device(gpu().device()));
  return {ops::ConvLayout::WinogradOcLanes4x4, k.layout == ops::ConvLayout::WinogradOcLanes4x4 && k.weights_first};
}

}  // namespace

std::vector<ops::ConvKernel> winograd_kernels(bool is_3d) {
  if (kernels_asked() == "direct") return {};
  if (defaults_only()) return default_winograd_kernels(is_3d);
  std::vector<ops::ConvKernel> kernels{ops::ConvLayout::Winograd2x2};
  if (ops::winograd_oc_lanes_supported(gpu().device())) kernels.push_back(default_oc_lanes_4x4());
  return kernels;
}

std::vector<ops::ConvKernel> kernels_to_test(bool winograd_possible, bool is_3d) {
  std::vector<ops::ConvKernel> kernels{ops::ConvLayout::Direct};
  if (winograd_possible) {
    for (const ops::ConvKernel& kernel : winograd_kernels(is_3d)) kernels.push_back(kernel);
    if (ops::winograd_oc_lanes_supported(gpu().device()) && kernels_asked() == "all") {
      ops::ConvKernel other = default_oc_lanes_4x4();
      other.weights_first = !other.weights_first;
      kernels.push_back(other);
      kernels.push_back(ops::ConvLayout::WinogradOcLanes);
    }
  }
  return kernels;
}

std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w) {
  return ops::pack_channels4(planar, batch, c, static_cast<size_t>(h) * w);
}

}  // namespace vkdps::testing
