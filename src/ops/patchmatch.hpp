// One pass of PatchMatch multi-view stereo (patchmatch.comp): random
// initialisation, scoring of given hypotheses, or one checkerboard colour's
// propagation and refinement.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "ops/op_context.hpp"

namespace vkdps::ops {

// The shader's view of one source: rows of [M | k] (M = K_s R K_r^-1, k = K_s t,
// R, t taking reference-camera points to the source camera) and of [B | b]
// (B = K_r R^T K_s^-1, b = -K_r R^T t, back from the source): 24 floats.
std::array<float, 24> patchmatch_source_geometry(const std::array<double, 9>& K_ref, const std::array<double, 9>& K_src,
                                                 const std::array<double, 9>& R, const std::array<double, 3>& t);
// The first two rows of K_r^-1, each padded to 4 floats.
std::array<float, 8> patchmatch_inverse_intrinsics(const std::array<double, 9>& K_ref);
// Row 0 or 1 of patchmatch_inverse_intrinsics, the vec4 of the PatchMatch shaders' push constants.
inline std::array<float, 4> inverse_intrinsics_row(const std::array<float, 8>& inverse_intrinsics, int row) {
  const float* r = inverse_intrinsics.data() + 4 * row;
  return {r[0], r[1], r[2], r[3]};
}
// A source image as the shader samples it: per pixel the bilinear coefficients
// (a, b, c, d) of I(x + fx, y + fy) = a + b fx + (c + d fx) fy over the pixel's
// 2 x 2 neighbourhood (the last row and column repeated): 4 h w floats, one
// fetch and three multiply-adds a sample.
std::vector<float> patchmatch_quads(const float* grey, int h, int w);

enum class PatchMatchMode : int { RandomInit = 0, Score = 1, Update = 2 };

struct PatchMatchArgs {
  DeviceSpan ref_grey;      // h x w
  DeviceSpan source_quads;  // sources x h x w x 4, from patchmatch_quads
  DeviceSpan source_depth;  // sources x h x w, 0 = invalid; read when geometric
  DeviceSpan geometry;      // sources x 24, from patchmatch_source_geometry
  DeviceSpan hypotheses;    // h x w x 4: (nx, ny, nz, depth)
  DeviceSpan costs;         // h x w
  std::array<float, 8> inverse_intrinsics{};
  int h = 0, w = 0, sources = 0;
  int best = 1;                // without a view selection, the multi-view cost averages the `best` lowest source costs
  bool view_selection = true;  // Update: ACMH's per-pixel view selection (patchmatch.comp)
  bool geometric = false;
  uint32_t seed = 0;
  float min_depth = 0, max_depth = 0;
  PatchMatchMode mode = PatchMatchMode::RandomInit;
  int parity = 0;  // Update: the colour (x + y) & 1 updated
  int iteration = 0;
  float perturbation = 0;  // Update: relative depth / normal perturbation of the refinement
};

// Throws InvalidArgument for a source count outside 1..MAX_SOURCES or `best`
// outside 1..sources, LimitExceeded when a span exceeds a binding.
void record_patchmatch(OpContext& ctx, const PatchMatchArgs& args);
int patchmatch_max_sources();

}  // namespace vkdps::ops
