// The classical plane sweep's ops: ZNCC matching cost, box filtering and the
// guided filter's two pointwise stages (edge-aware cost-volume filtering).
#pragma once

#include "ops/op_context.hpp"

namespace vkdps::ops {

struct ZnccCostArgs {
  DeviceSpan reference;  // h x w, intensities offset by +1 (see zncc_cost.comp)
  DeviceSpan warped;     // labels x h x w, from record_plane_sweep with c_ref = 0
  DeviceSpan cost;       // labels x h x w
  int h = 0, w = 0, labels = 0, radius = 3;
  bool accumulate = false;  // add to cost instead of overwriting it
  float weight = 1.0f;      // e.g. 1 / number of source views
};

// The largest window radius the shader holds column sums for (MAX_RADIUS in
// zncc_cost.comp); record_zncc_cost throws LimitExceeded beyond it.
inline constexpr int kMaxZnccRadius = 8;

void record_zncc_cost(OpContext& ctx, const ZnccCostArgs& args);

// The largest radius the box filter's shader holds prefix sums for (MAX_RADIUS
// in box_filter.comp); record_box_filter throws LimitExceeded beyond it.
inline constexpr int kMaxBoxRadius = 16;

// Box mean of radius r over `planes` planes of h x w (normalised by the
// in-image window area), optionally of input * guide. `scratch` holds one
// intermediate of the same size as input.
void record_box_filter(OpContext& ctx, DeviceSpan input, DeviceSpan output, DeviceSpan scratch, int planes, int h,
                       int w, int radius, const DeviceSpan* multiply_by_guide = nullptr);

// stats: [guide I][mean I][var I], three h x w planes.
// Stage 0: a, b from mean(p), mean(I p). Stage 1: q = mean(a) I + mean(b) (b unused).
void record_guided_coefficients(OpContext& ctx, DeviceSpan mean_p, DeviceSpan mean_ip, DeviceSpan stats, DeviceSpan a,
                                DeviceSpan b, int planes, int h, int w, float eps);
void record_guided_output(OpContext& ctx, DeviceSpan mean_a, DeviceSpan mean_b, DeviceSpan stats, DeviceSpan q,
                          int planes, int h, int w);

}  // namespace vkdps::ops
