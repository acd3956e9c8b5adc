// PatchMatch's median of the final planes (patchmatch_median.comp;
// net::median_filter is its reference).
#pragma once

#include <array>

#include "ops/op_context.hpp"

namespace vkdps::ops {

struct PatchMatchMedianArgs {
  DeviceSpan planes, filtered;                // h x w x 4 (nx, ny, nz, depth; depth 0 = invalid), in and out
  std::array<float, 8> inverse_intrinsics{};  // patchmatch_inverse_intrinsics
  int h = 0, w = 0, radius = 0;
  float min_depth = 0, max_depth = 0;
};

// Throws InvalidArgument for spans that do not start on whole vec4s.
void record_patchmatch_median(OpContext& ctx, const PatchMatchMedianArgs& args);

}  // namespace vkdps::ops
