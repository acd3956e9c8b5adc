#version 450
#extension GL_GOOGLE_include_directive : require
// Builds a chunk of DPSNet's cost volume for one source view, label-major:
// out[label][0 .. c_ref)         = reference features (copied, the same for every label)
// out[label][c_ref .. c_ref+c_src) = source features warped through the homography of the
//                                  fronto-parallel plane at depth d = labels * min_depth / (label + 1e-16).
// For reference pixel (x, y): p = d * M * [x, y, 1] + k with M = K R K^-1, k = K t (feature-scale K),
// z = max(p.z, 1e-3), (u, v) = (p.x / z, p.y / z). A sample outside [0, w-1] x [0, h-1] is zero as a
// whole; inside, bilinear taps that fall off the map read zero (grid_sample, align_corners = true).
// The features and each label of the output are planar or packed (ops::ChannelLayout, one
// layout for all three).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Reference { float ref_feat[]; };
layout(std430, binding = 1) readonly buffer Source { float src_feat[]; };
layout(std430, binding = 2) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  vec4 m0, m1, m2;  // rows of M in xyz, k in w
  uint ref_base, src_base, out_base;
  int c_ref, c_src, h, w;
  int labels;
  int first_label;      // absolute label of z = 0
  int out_label_first;  // absolute label stored at out_base
  float min_depth;
  int packed;  // 1: ChannelLayout::Packed4, 0: planar
} p;

#include "channel_layout.glsl"

void main() {
  int x = int(gl_GlobalInvocationID.x);
  int yy = int(gl_GlobalInvocationID.y);
  int label = p.first_label + int(gl_GlobalInvocationID.z);
  if (x >= p.w || yy >= p.h || label >= p.labels) return;

  const int plane = p.h * p.w;
  const int pix = yy * p.w + x;
  const bool packed = p.packed != 0;
  const uint out_label = p.out_base + uint((label - p.out_label_first) * (p.c_ref + p.c_src) * plane);
  for (int c = 0; c < p.c_ref; ++c)
    y[out_label + uint(channel_index(c, pix, plane, packed))] =
        ref_feat[p.ref_base + uint(channel_index(c, pix, plane, packed))];

  float depth = float(p.labels) * p.min_depth / (float(label) + 1e-16);
  vec3 ray = vec3(float(x), float(yy), 1.0);
  vec3 q = depth * vec3(dot(p.m0.xyz, ray), dot(p.m1.xyz, ray), dot(p.m2.xyz, ray)) +
           vec3(p.m0.w, p.m1.w, p.m2.w);
  float z = max(q.z, 1e-3);
  float u = q.x / z, v = q.y / z;
  bool inside = u >= 0.0 && u <= float(p.w - 1) && v >= 0.0 && v <= float(p.h - 1);
  if (!inside) {
    for (int c = 0; c < p.c_src; ++c) y[out_label + uint(channel_index(p.c_ref + c, pix, plane, packed))] = 0.0;
    return;
  }
  int x0 = int(floor(u)), y0 = int(floor(v));
  float lx = u - float(x0), ly = v - float(y0);
  // Taps past the last row/column get weight exactly 0 at the border but must not be read.
  bool has_x1 = x0 + 1 < p.w, has_y1 = y0 + 1 < p.h;
  float w00 = (1.0 - lx) * (1.0 - ly), w01 = lx * (1.0 - ly), w10 = (1.0 - lx) * ly, w11 = lx * ly;
  const int i00 = y0 * p.w + x0;
  // The four taps' distances from tap 00 in either layout (one pixel is 4 floats when packed).
  const uint dx = packed ? 4u : 1u, dy = uint(p.w) * dx;
  for (int c = 0; c < p.c_src; ++c) {
    uint base = p.src_base + uint(channel_index(c, i00, plane, packed));
    float s = w00 * src_feat[base];
    if (has_x1) s += w01 * src_feat[base + dx];
    if (has_y1) s += w10 * src_feat[base + dy];
    if (has_x1 && has_y1) s += w11 * src_feat[base + dy + dx];
    y[out_label + uint(channel_index(p.c_ref + c, pix, plane, packed))] = s;
  }
}
