#include "conv_test_util.hpp"

#include "ops/winograd_oc_lanes.hpp"

#include <cmath>

namespace vkdps::testing {

ConvLayer make_layer(int in_c, int out_c, int taps, bool with_bias, bool with_bn, std::mt19937& rng,
                     ops::ConvLayout layout) {
  ConvLayer layer;
  float bound = 1.0f / std::sqrt(static_cast<float>(in_c * taps));
  layer.weights = random_values(static_cast<size_t>(out_c) * in_c * taps, rng, -bound, bound);
  if (with_bias) layer.bias = random_values(out_c, rng, -0.5f, 0.5f);
  if (with_bn) {
    layer.scale = random_values(out_c, rng, 0.5f, 1.5f);
    layer.shift = random_values(out_c, rng, -0.5f, 0.5f);
  }
  auto packed = ops::pack_conv(in_c, out_c, taps, layer.weights.data(), with_bias ? layer.bias.data() : nullptr,
                               with_bn ? layer.scale.data() : nullptr, with_bn ? layer.shift.data() : nullptr, layout);
  layer.layout = packed.layout;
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

const char* layout_name(ops::ConvLayout layout) {
  switch (layout) {
    case ops::ConvLayout::Winograd2x2:
      return " [winograd]";
    case ops::ConvLayout::WinogradOcLanes:
      return " [winograd oc lanes]";
    case ops::ConvLayout::WinogradOcLanes4x4:
      return " [winograd 4x4 oc lanes]";
    case ops::ConvLayout::Direct:
      break;
  }
  return " [direct]";
}

std::vector<ops::ConvLayout> winograd_layouts() {
  std::vector<ops::ConvLayout> layouts{ops::ConvLayout::Winograd2x2};
  if (ops::winograd_oc_lanes_supported(gpu().device())) layouts.push_back(ops::ConvLayout::WinogradOcLanes4x4);
  return layouts;
}

std::vector<ops::ConvLayout> layouts_to_test(bool winograd_possible) {
  std::vector<ops::ConvLayout> layouts{ops::ConvLayout::Direct};
  if (winograd_possible) {
    for (auto layout : winograd_layouts()) layouts.push_back(layout);
    if (ops::winograd_oc_lanes_supported(gpu().device())) layouts.push_back(ops::ConvLayout::WinogradOcLanes);
  }
  return layouts;
}

std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w) {
  return ops::pack_channels4(planar, batch, c, static_cast<size_t>(h) * w);
}

}  // namespace vkdps::testing
