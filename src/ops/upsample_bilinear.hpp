// Bilinear resizing (align_corners = false), for DPSNet's spatial pyramid
// branches (upsample_bilinear.comp).
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {
// input: channels x in_h x in_w; output: channels x out_h x out_w; both in `layout`
// (Packed4: channels a multiple of 4).
void record_upsample_bilinear(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                              int out_h, int out_w, ChannelLayout layout = ChannelLayout::Planar);

}  // namespace vkdps::ops
