#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_samplerless_texture_functions : require
// PatchMatch's median (net::median_filter is its CPU reference): each valid pixel (depth > 0)
// takes the plane of the pixel whose depth is the median of the valid depths in its
// (2 radius + 1)^2 window, clipped to the image: the element (n - 1) / 2 of the window ordered by
// (depth, pixel index). Its depth is where its own ray meets that plane, or the median depth
// where that leaves the range. The median is found without storing the window: a radix select
// over the depths' bits (positive floats order as their bit patterns), a pass over the window
// per bit below those all its depths share, then the pass that finds the tie's pixel in index
// order.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(binding = 0) uniform textureBuffer plane_depth;              // [h][w][4] read as R32F: the depth of pixel i at 4 i + 3
layout(std430, binding = 1) readonly buffer Planes { vec4 planes[]; };  // [h][w] (nx, ny, nz, depth), the same
layout(std430, binding = 2) writeonly buffer Filtered { vec4 filtered[]; };

layout(push_constant) uniform Params {
  vec4 kinv0, kinv1;  // the first two rows of K^-1
  uint depth_base, plane_base, filtered_base;
  int h, w, radius;
  float min_depth, max_depth;
} p;

#include "patchmatch_plane.glsl"

float depth_at(int qx, int qy) { return texelFetch(plane_depth, int(p.depth_base) + 4 * (qy * p.w + qx) + 3).x; }

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
  if (x >= p.w || y >= p.h) return;
  int i = y * p.w + x;
  vec4 own = planes[p.plane_base + uint(i)];
  if (!(own.w > 0.0)) {
    filtered[p.filtered_base + uint(i)] = own;
    return;
  }
  ivec2 lo = max(ivec2(x, y) - p.radius, ivec2(0)), hi = min(ivec2(x, y) + p.radius, ivec2(p.w - 1, p.h - 1));
  int valid = 0;
  uint low_key = ~0u, high_key = 0u;
  for (int qy = lo.y; qy <= hi.y; ++qy)
    for (int qx = lo.x; qx <= hi.x; ++qx) {
      float d = depth_at(qx, qy);
      if (!(d > 0.0)) continue;
      ++valid;
      low_key = min(low_key, floatBitsToUint(d));
      high_key = max(high_key, floatBitsToUint(d));
    }
  // Every depth of the window shares the bits above the highest one where its least and greatest
  // differ (at most bit 30: positive floats): the select starts there, a window of similar depths
  // in a few passes. The rank still to find among the depths whose bits above `bit` equal the
  // prefix's.
  int top = findMSB(low_key ^ high_key);
  uint rank = uint(valid - 1) / 2u, prefix = low_key & (~0u << uint(top + 1));
  for (int bit = top; bit >= 0; --bit) {
    uint above = ~0u << uint(bit + 1);
    uint zeros = 0u;
    for (int qy = lo.y; qy <= hi.y; ++qy)
      for (int qx = lo.x; qx <= hi.x; ++qx) {
        float d = depth_at(qx, qy);
        uint key = floatBitsToUint(d);
        zeros += d > 0.0 && (key & above) == prefix && (key & (1u << uint(bit))) == 0u ? 1u : 0u;
      }
    if (rank >= zeros) {
      rank -= zeros;
      prefix |= 1u << uint(bit);
    }
  }
  // The median depth's bits are the prefix; the rank-th pixel holding it, in index order.
  ivec2 median = ivec2(x, y);
  for (int qy = lo.y; qy <= hi.y; ++qy)
    for (int qx = lo.x; qx <= hi.x; ++qx) {
      bool equal = floatBitsToUint(depth_at(qx, qy)) == prefix;
      if (equal && rank == 0u) median = ivec2(qx, qy);
      rank -= equal ? 1u : 0u;
    }
  vec4 chosen = planes[p.plane_base + uint(median.y * p.w + median.x)];
  float d = depth_on_plane(p.kinv0, p.kinv1, chosen, median, ivec2(x, y));
  filtered[p.filtered_base + uint(i)] = vec4(chosen.xyz, d >= p.min_depth && d <= p.max_depth ? d : chosen.w);
}
