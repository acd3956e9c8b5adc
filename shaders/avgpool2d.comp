#version 450
#extension GL_GOOGLE_include_directive : require
// Average pooling with kernel = stride = K, no padding, floor mode: out = floor(in / K), planar
// or packed (both maps in one layout).
// Sums in fp32 whatever the storage, so 32x32 windows cannot overflow (ncnn #2697).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base;
  int channels, in_h, in_w, out_h, out_w, kernel;
  int packed;  // 1: ChannelLayout::Packed4, 0: planar
} p;

#include "channel_layout.glsl"

void main() {
  int ox = int(gl_GlobalInvocationID.x);
  int oy = int(gl_GlobalInvocationID.y);
  int c = int(gl_GlobalInvocationID.z);
  if (ox >= p.out_w || oy >= p.out_h || c >= p.channels) return;
  const bool packed = p.packed != 0;
  float sum = 0.0;
  for (int ky = 0; ky < p.kernel; ++ky) {
    const int row = (oy * p.kernel + ky) * p.in_w + ox * p.kernel;
    for (int kx = 0; kx < p.kernel; ++kx) sum += x[p.in_base + uint(channel_index(c, row + kx, p.in_h * p.in_w, packed))];
  }
  const int at = channel_index(c, oy * p.out_w + ox, p.out_h * p.out_w, packed);
  y[p.out_base + uint(at)] = sum / float(p.kernel * p.kernel);
}
