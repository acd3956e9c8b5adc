// 3x3x3 convolution, padding 1, on label-major volumes [D][C][H][W], with bias /
// folded batch norm, ReLU and a residual add fused. Volumes larger than one
// storage-buffer binding are processed in label chunks.
#pragma once

#include "ops/conv_common.hpp"

namespace vkdps::ops {

struct Conv3dShape {
  int in_channels = 0;
  int out_channels = 0;
  Activation activation = Activation::None;  // None or ReLU
  bool residual = false;
  // With `residual`: add a label-independent map before the activation instead,
  // y = act(conv(x) * scale + shift + map), as the other part of a conv whose input channels
  // were split. `Conv3dArgs::residual` then holds three out_channels x h x w maps: for interior
  // labels, for label 0 and for label depth - 1. Winograd layout only.
  bool residual_before_activation = false;
};

struct Conv3dArgs {
  DeviceSpan input;     // depth x in_channels x h x w
  DeviceSpan output;    // depth x out_channels x h x w
  DeviceSpan residual;  // like output; used when shape.residual (may alias output)
  int depth = 0, h = 0, w = 0;
  // Test hook: at most this many output labels per dispatch (0 = as many as fit a binding).
  int max_labels_per_dispatch = 0;
  // Layouts of each label of the input and of the output (the residual has the output's);
  // Packed4 needs channel counts that are multiples of 4, and an output in Packed4 Winograd
  // weights (the direct kernel reads either layout and writes planar).
  ChannelLayout input_layout = ChannelLayout::Planar, output_layout = ChannelLayout::Planar;
};

void record_conv3d(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights, const Conv3dArgs& args);

}  // namespace vkdps::ops
