// 2D convolution (NCHW) with bias / folded batch norm, activation and a
// residual add fused: y = act(conv(x) * scale + shift) + residual.
#pragma once

#include "ops/conv_common.hpp"

namespace vkdps::ops {

struct Conv2dShape {
  int in_channels = 0;
  int out_channels = 0;
  int kernel = 3;  // 1 or 3
  int stride = 1;  // 1 or 2
  int dilation = 1;
  int padding = 0;
  Activation activation = Activation::None;
  bool residual = false;
  // With `residual`: add it before the activation, y = act(conv(x) * scale + shift + residual),
  // as the other part of a conv whose input channels were split.
  bool residual_before_activation = false;
};

struct Conv2dArgs {
  DeviceSpan input;     // batch x in_channels x in_h x in_w
  DeviceSpan output;    // batch x out_channels x out_h x out_w
  DeviceSpan residual;  // like output; used when shape.residual
  int batch = 1;
  int in_h = 0, in_w = 0;
  // Element distance between consecutive batch items; 0 means densely packed.
  size_t in_batch_stride = 0, out_batch_stride = 0, res_batch_stride = 0;
  // Every batch item adds the same residual (one item's worth); res_batch_stride is ignored.
  bool residual_shared = false;
  // Layouts of the input and of the output (the residual has the output's); Packed4 needs
  // channel counts that are multiples of 4.
  ChannelLayout input_layout = ChannelLayout::Planar, output_layout = ChannelLayout::Planar;
  // Test hook: at most this many batch items per dispatch (0 = as many as fit a binding).
  int max_batch_per_dispatch = 0;
};

void record_conv2d(OpContext& ctx, const Conv2dShape& shape, const ConvWeights& weights, const Conv2dArgs& args);

}  // namespace vkdps::ops
