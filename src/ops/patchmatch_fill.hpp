// PatchMatch's fill of unmatched pixels (patchmatch_fill_scan.comp, then
// patchmatch_fill.comp; net::fill_unmatched is its reference), which also
// turns the final hypotheses into planes: (0, 0, 0, 0) where the cost is
// max_cost or more.
#pragma once

#include <array>

#include "ops/op_context.hpp"

namespace vkdps::ops {

struct PatchMatchFillArgs {
  DeviceSpan planes, costs;                   // h x w x 4 (nx, ny, nz, depth) and h x w: a pass's hypotheses and costs
  DeviceSpan nearest;                         // 4 x h x w ints of scratch (patchmatch_fill_nearest_elements)
  DeviceSpan filled;                          // h x w x 4: the planes out
  std::array<float, 8> inverse_intrinsics{};  // patchmatch_inverse_intrinsics
  int h = 0, w = 0;
  // net::PatchMatchOptions' max_cost, fill_below_confidence, fill_distance and
  // fill_max_change; a threshold of 0 fills nothing.
  float max_cost = 0, below_confidence = 0, max_change = 0;
  int distance = 0;
  float min_depth = 0, max_depth = 0;
};

size_t patchmatch_fill_nearest_elements(int h, int w);
// How far inside a run of matched pixels a fill candidate lies (the shader's FILL_INSET).
int patchmatch_fill_inset();
// Throws InvalidArgument for plane spans that do not start on whole vec4s.
void record_patchmatch_fill(OpContext& ctx, const PatchMatchFillArgs& args);

}  // namespace vkdps::ops
