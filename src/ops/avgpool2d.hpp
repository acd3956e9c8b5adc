// Average pooling (kernel = stride, floor mode), for DPSNet's spatial pyramid
// branches (avgpool2d.comp).
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {

// input: channels x in_h x in_w; output: channels x floor(in_h/k) x floor(in_w/k); both in
// `layout` (Packed4: channels a multiple of 4).
void record_avgpool2d(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w, int kernel,
                      ChannelLayout layout = ChannelLayout::Planar);

}  // namespace vkdps::ops
