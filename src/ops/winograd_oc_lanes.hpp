// Winograd F(2x2, 3x3) or F(4x4, 3x3) convolution with the lanes of a subgroup over output
// channels (shaders/winograd_oc_lanes.comp): the kernel for CPU devices, where it runs closer
// to the mul+add ceiling than conv2d_winograd.comp / conv3d_winograd.comp (bench/README.md).
// record_conv2d and record_conv3d call it for weights in ConvLayout::WinogradOcLanes (F(2x2))
// and WinogradOcLanes4x4 (F(4x4)).
#pragma once

#include "ops/conv_common.hpp"

namespace vkdps::ops {

struct WinogradOcLanesShape {
  int in_channels = 0, out_channels = 0;
  int dilation = 1, padding = 1;
  // 1: a 2D conv of each item; 3: 3x3x3 over items (labels) x h x w, padding 1 along the items.
  int depth_taps = 1;
  Activation activation = Activation::None;
  // 0 none, 1 added after the activation, 2 before it, 3 (3x3x3 only) one of three maps before
  // it: for interior items, item 0 and the last item, out_channels x h x w each.
  int residual_mode = 0;
};

struct WinogradOcLanesArgs {
  DeviceSpan input, output, residual;
  int items = 1;
  int in_h = 0, in_w = 0;
  // Element distances between consecutive items; a residual stride of 0 adds one map to every item.
  size_t in_item_stride = 0, out_item_stride = 0, res_item_stride = 0;
  bool packed_in = false, packed_out = false;
  int max_items_per_dispatch = 0;  // test hook: 0 = as many as fit the bindings
};

// Output channels of the kernel's weights: padded to 32, two blocks of the widest subgroup.
int winograd_oc_lanes_padded_channels(int out_channels);

// The device can run the kernel: subgroups of 8 or 16 lanes with shuffles in compute shaders.
bool winograd_oc_lanes_supported(const vk::Device& device);

void record_winograd_oc_lanes(OpContext& ctx, const WinogradOcLanesShape& shape, const ConvWeights& weights,
                              const WinogradOcLanesArgs& args);

}  // namespace vkdps::ops
