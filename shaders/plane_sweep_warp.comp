#version 450
#extension GL_EXT_samplerless_texture_functions : require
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
//
// Written for lavapipe, which runs both sides of every branch and loads a storage buffer lane
// by lane: the features are read through texel buffers (one gather a fetch, four channels when
// packed), a packed output is stored a texel at a time, and a sample outside the map is
// computed at clamped coordinates and then replaced by zero, with no branch (bench/README.md).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// 1: ChannelLayout::Packed4 (texels of four channels), 0: planar.
layout(constant_id = 0) const int PACKED = 0;
const int CHANNELS_PER_TEXEL = PACKED != 0 ? 4 : 1;

layout(binding = 0) uniform textureBuffer ref_feat;  // R32F, or RGBA32F when PACKED
layout(binding = 1) uniform textureBuffer src_feat;  // the same
// vec4s so that a packed output is stored a texel at a time; out_base, in floats, is then a
// multiple of 4.
layout(std430, binding = 2) writeonly buffer Output { vec4 y4[]; };

layout(push_constant) uniform Params {
  vec4 m0, m1, m2;  // rows of M in xyz, k in w
  int ref_base, src_base;  // in texels
  int out_base;            // in floats
  int c_ref, c_src, h, w;
  int labels;
  int first_label;      // absolute label of z = 0
  int out_label_first;  // absolute label stored at out_base
  float min_depth;
} p;

// Stores texel t (channels t * CHANNELS_PER_TEXEL ..) of pixel pix of the label starting at
// float out_label.
void store(int out_label, int t, int pix, int plane, vec4 value) {
  if (PACKED != 0) {
    y4[(out_label >> 2) + t * plane + pix] = value;
  } else {
    const int at = out_label + t * plane + pix;
    y4[at >> 2][at & 3] = value.x;
  }
}

void main() {
  const int x = int(gl_GlobalInvocationID.x);
  const int yy = int(gl_GlobalInvocationID.y);
  const int label = p.first_label + int(gl_GlobalInvocationID.z);
  if (x >= p.w || yy >= p.h || label >= p.labels) return;

  const int plane = p.h * p.w;
  const int pix = yy * p.w + x;
  const int out_label = p.out_base + (label - p.out_label_first) * (p.c_ref + p.c_src) * plane;
  const int ref_texels = p.c_ref / CHANNELS_PER_TEXEL, src_texels = p.c_src / CHANNELS_PER_TEXEL;
  for (int t = 0; t < ref_texels; ++t)
    store(out_label, t, pix, plane, texelFetch(ref_feat, p.ref_base + t * plane + pix));

  const float depth = float(p.labels) * p.min_depth / (float(label) + 1e-16);
  const vec3 ray = vec3(float(x), float(yy), 1.0);
  const vec3 q = depth * vec3(dot(p.m0.xyz, ray), dot(p.m1.xyz, ray), dot(p.m2.xyz, ray)) +
                 vec3(p.m0.w, p.m1.w, p.m2.w);
  const float z = max(q.z, 1e-3);
  const float u = q.x / z, v = q.y / z;
  const bool inside = u >= 0.0 && u <= float(p.w - 1) && v >= 0.0 && v <= float(p.h - 1);
  // Outside, any tap in the map will do (the sample is zeroed): the clamp keeps floor() and
  // the indices finite.
  const float uc = clamp(u, 0.0, float(p.w - 1)), vc = clamp(v, 0.0, float(p.h - 1));
  const int x0 = int(floor(uc)), y0 = int(floor(vc));
  const float lx = uc - float(x0), ly = vc - float(y0);
  // Taps past the last row/column get weight exactly 0 at the border but must not be read:
  // they read tap 00's row or column instead, and are not added.
  const bool has_x1 = x0 + 1 < p.w, has_y1 = y0 + 1 < p.h;
  const int x1 = has_x1 ? x0 + 1 : x0, y1 = has_y1 ? y0 + 1 : y0;
  const float w00 = (1.0 - lx) * (1.0 - ly), w01 = lx * (1.0 - ly), w10 = (1.0 - lx) * ly, w11 = lx * ly;
  const int i00 = y0 * p.w + x0, i01 = y0 * p.w + x1, i10 = y1 * p.w + x0, i11 = y1 * p.w + x1;
  for (int t = 0; t < src_texels; ++t) {
    const int base = p.src_base + t * plane;
    vec4 s = w00 * texelFetch(src_feat, base + i00);
    const vec4 s01 = w01 * texelFetch(src_feat, base + i01), s10 = w10 * texelFetch(src_feat, base + i10);
    const vec4 s11 = w11 * texelFetch(src_feat, base + i11);
    if (has_x1) s += s01;
    if (has_y1) s += s10;
    if (has_x1 && has_y1) s += s11;
    store(out_label, ref_texels + t, pix, plane, inside ? s : vec4(0.0));
  }
}
