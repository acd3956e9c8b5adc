// PatchMatch's planes carried from a level of a view to the next finer one
// (patchmatch_upsample.comp; net::upsample_hypotheses is its reference).
#pragma once

#include <array>

#include "ops/op_context.hpp"

namespace vkdps::ops {

struct PatchMatchUpsampleArgs {
  DeviceSpan coarse, fine;  // coarse_h x coarse_w x 4 and fine_h x fine_w x 4: (nx, ny, nz, depth)
  // The first two rows of each level's K^-1, padded to 4 floats (patchmatch_inverse_intrinsics).
  std::array<float, 8> coarse_inverse_intrinsics{}, fine_inverse_intrinsics{};
  int coarse_h = 0, coarse_w = 0, fine_h = 0, fine_w = 0;
  float min_depth = 0, max_depth = 0;
};

// Throws InvalidArgument for spans that do not start on whole vec4s.
void record_patchmatch_upsample(OpContext& ctx, const PatchMatchUpsampleArgs& args);

}  // namespace vkdps::ops
