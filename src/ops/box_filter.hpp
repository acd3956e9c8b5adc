// Box mean over cost-volume planes (box_filter.comp), the guided filter's
// window sums.
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {
// Box mean of radius r over `planes` planes of h x w (normalised by the
// in-image window area), optionally of input * guide. `scratch` holds one
// intermediate of the same size as input. Throws LimitExceeded for a radius
// beyond the largest the shader holds prefix sums for (MAX_RADIUS in box_filter.comp).
void record_box_filter(OpContext& ctx, DeviceSpan input, DeviceSpan output, DeviceSpan scratch, int planes, int h,
                       int w, int radius, const DeviceSpan* multiply_by_guide = nullptr);

}  // namespace vkdps::ops
