// The guided filter's two pointwise stages (guided_filter.comp): edge-aware
// cost-volume filtering with box_filter.hpp's means.
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {
// stats: [guide I][mean I][var I], three h x w planes.
// Stage 0: a, b from mean(p), mean(I p). Stage 1: q = mean(a) I + mean(b) (b unused).
void record_guided_coefficients(OpContext& ctx, DeviceSpan mean_p, DeviceSpan mean_ip, DeviceSpan stats, DeviceSpan a,
                                DeviceSpan b, int planes, int h, int w, float eps);
void record_guided_output(OpContext& ctx, DeviceSpan mean_a, DeviceSpan mean_b, DeviceSpan stats, DeviceSpan q,
                          int planes, int h, int w);

}  // namespace vkdps::ops
