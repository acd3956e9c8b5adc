// Average pooling (kernel = stride, floor mode) and bilinear resizing
// (align_corners = false), the two ops of DPSNet's spatial pyramid branches.
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {

// input: channels x in_h x in_w; output: channels x floor(in_h/k) x floor(in_w/k).
void record_avgpool2d(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                      int kernel);

// input: channels x in_h x in_w; output: channels x out_h x out_w.
void record_upsample_bilinear(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                              int out_h, int out_w);

}  // namespace vkdps::ops
