#version 450
#extension GL_GOOGLE_include_directive : require
// The second half of PatchMatch's fill (net::fill_unmatched is its CPU reference): every pixel's
// final plane, (0, 0, 0, 0) where its cost is max_cost or more; where the pixel is not matched
// (patchmatch_fill_scan.comp), the plane of the nearest of its four directions' candidates
// within `distance` pixels (the first found on a tie) that puts it inside the depth range and
// moves the depth less than max_change relative to the candidate's, carried to its ray. A distance
// of 0 fills nothing.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Planes { vec4 planes[]; };      // [h][w] (nx, ny, nz, depth)
layout(std430, binding = 1) readonly buffer Costs { float cost[]; };        // [h][w]
layout(std430, binding = 2) readonly buffer Nearest { int nearest[]; };     // [direction][h][w]
layout(std430, binding = 3) writeonly buffer Filled { vec4 filled[]; };     // [h][w]

layout(push_constant) uniform Params {
  vec4 kinv0, kinv1;  // the first two rows of K^-1
  uint plane_base, cost_base, nearest_base, filled_base;
  int h, w;
  float max_cost, below_confidence, max_change, min_depth, max_depth;
  int distance;
} p;

#include "patchmatch_plane.glsl"

vec4 plane_of(int i) { return cost[p.cost_base + uint(i)] < p.max_cost ? planes[p.plane_base + uint(i)] : vec4(0.0); }

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
  if (x >= p.w || y >= p.h) return;
  int i = y * p.w + x;
  vec4 own = plane_of(i);
  float c = cost[p.cost_base + uint(i)];
  bool matched = own.w > 0.0 && clamp(1.0 - c, 0.0, 1.0) >= p.below_confidence;
  vec4 result = own;
  if (!matched && p.distance > 0) {
    int chosen_distance = p.distance + 1;
    for (int direction = 0; direction < 4; ++direction) {
      int from = nearest[p.nearest_base + uint(direction * p.h * p.w + i)];
      if (from < 0) continue;
      ivec2 f = ivec2(from % p.w, from / p.w);
      int distance = abs(f.x - x) + abs(f.y - y);
      if (distance >= chosen_distance) continue;
      vec4 candidate = plane_of(from);
      float d = depth_on_plane(p.kinv0, p.kinv1, candidate, f, ivec2(x, y));
      // A plane seen at a grazing angle carries far: beyond the ratio, not at all.
      if (!(d >= p.min_depth && d <= p.max_depth) || !(abs(d - candidate.w) <= p.max_change * candidate.w)) continue;
      chosen_distance = distance;
      result = vec4(candidate.xyz, d);
    }
  }
  filled[p.filled_base + uint(i)] = result;
}
