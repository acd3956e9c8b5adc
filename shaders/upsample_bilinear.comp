#version 450
#extension GL_GOOGLE_include_directive : require
// Bilinear resize of a C x h x w map to C x H x W with align_corners = false (PyTorch's
// upsample_bilinear2d given an output size): src = (dst + 0.5) * in/out - 0.5, clamped at 0.
// Planar or packed (both maps in one layout).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base;
  int channels, in_h, in_w, out_h, out_w;
  float scale_y, scale_x;  // in_h / out_h, in_w / out_w
  int packed;              // 1: ChannelLayout::Packed4, 0: planar
} p;

#include "channel_layout.glsl"

float at(int c, int iy, int ix) {
  return x[p.in_base + uint(channel_index(c, iy * p.in_w + ix, p.in_h * p.in_w, p.packed != 0))];
}

void main() {
  int ox = int(gl_GlobalInvocationID.x);
  int oy = int(gl_GlobalInvocationID.y);
  int c = int(gl_GlobalInvocationID.z);
  if (ox >= p.out_w || oy >= p.out_h || c >= p.channels) return;
  float sy = max((float(oy) + 0.5) * p.scale_y - 0.5, 0.0);
  float sx = max((float(ox) + 0.5) * p.scale_x - 0.5, 0.0);
  int y0 = int(sy), x0 = int(sx);
  int y1 = min(y0 + 1, p.in_h - 1), x1 = min(x0 + 1, p.in_w - 1);
  float ly = sy - float(y0), lx = sx - float(x0);
  float v00 = at(c, y0, x0), v01 = at(c, y0, x1), v10 = at(c, y1, x0), v11 = at(c, y1, x1);
  float v = (1.0 - ly) * ((1.0 - lx) * v00 + lx * v01) + ly * ((1.0 - lx) * v10 + lx * v11);
  y[p.out_base + uint(channel_index(c, oy * p.out_w + ox, p.out_h * p.out_w, p.packed != 0))] = v;
}
