// ZNCC matching cost of the classical plane sweep (zncc_cost.comp).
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

// Throws LimitExceeded for a radius beyond the largest the shader holds column
// sums for (MAX_RADIUS in zncc_cost.comp).
void record_zncc_cost(OpContext& ctx, const ZnccCostArgs& args);

}  // namespace vkdps::ops
