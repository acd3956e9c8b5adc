#version 450
// 2D convolution, NCHW, with the epilogue fused: y = act(conv(x) * scale + shift) + residual.
// Each invocation computes 4 neighbouring output pixels along x for 8 output channels, so
// every input value loaded feeds 8 multiply-adds and every weight vec4 feeds 4 pixels.
// Weights are pre-packed on the host as [oc_block][ic][ky][kx][8 oc] (zero-padded oc).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int KERNEL = 3;
layout(constant_id = 1) const int ACTIVATION = 0;  // 0 none, 1 ReLU, 2 LeakyReLU(0.1)
layout(constant_id = 2) const int HAS_RESIDUAL = 0;

const int PX = 4;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Weights { vec4 w[]; };
layout(std430, binding = 2) readonly buffer Epilogue { vec4 e[]; };  // [oc_block][scale0, scale1, shift0, shift1]
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(std430, binding = 4) readonly buffer Residual { float r[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base, res_base;
  uint w_base, e_base;  // in vec4 units
  int in_c, in_h, in_w;
  int out_c, out_h, out_w;
  int stride, dilation, pad;
  uint in_batch_stride, out_batch_stride, res_batch_stride;
  int oc_blocks;
} p;

void main() {
  int ox0 = int(gl_GlobalInvocationID.x) * PX;
  int oy = int(gl_GlobalInvocationID.y);
  int n = int(gl_GlobalInvocationID.z) / p.oc_blocks;
  int ocb = int(gl_GlobalInvocationID.z) - n * p.oc_blocks;
  if (ox0 >= p.out_w || oy >= p.out_h) return;

  vec4 acc_lo[PX], acc_hi[PX];
  for (int i = 0; i < PX; ++i) { acc_lo[i] = vec4(0.0); acc_hi[i] = vec4(0.0); }

  uint plane = uint(p.in_h * p.in_w);
  uint in_n = p.in_base + uint(n) * p.in_batch_stride;
  int wbase = int(p.w_base) + ocb * p.in_c * KERNEL * KERNEL * 2;
  for (int ic = 0; ic < p.in_c; ++ic) {
    uint in_plane = in_n + uint(ic) * plane;
    for (int ky = 0; ky < KERNEL; ++ky) {
      int iy = oy * p.stride - p.pad + ky * p.dilation;
      if (iy < 0 || iy >= p.in_h) continue;
      uint row = in_plane + uint(iy * p.in_w);
      for (int kx = 0; kx < KERNEL; ++kx) {
        int widx = wbase + ((ic * KERNEL + ky) * KERNEL + kx) * 2;
        vec4 w_lo = w[widx];
        vec4 w_hi = w[widx + 1];
        int ix0 = ox0 * p.stride - p.pad + kx * p.dilation;
        for (int i = 0; i < PX; ++i) {
          int ix = ix0 + i * p.stride;
          float v = (ix >= 0 && ix < p.in_w) ? x[row + uint(ix)] : 0.0;
          acc_lo[i] += v * w_lo;
          acc_hi[i] += v * w_hi;
        }
      }
    }
  }

  vec4 scale_lo = e[p.e_base + uint(ocb * 4 + 0)], scale_hi = e[p.e_base + uint(ocb * 4 + 1)];
  vec4 shift_lo = e[p.e_base + uint(ocb * 4 + 2)], shift_hi = e[p.e_base + uint(ocb * 4 + 3)];
  uint out_plane = uint(p.out_h * p.out_w);
  for (int i = 0; i < PX; ++i) {
    int ox = ox0 + i;
    if (ox >= p.out_w) break;
    vec4 v[2];
    v[0] = acc_lo[i] * scale_lo + shift_lo;
    v[1] = acc_hi[i] * scale_hi + shift_hi;
    for (int h = 0; h < 2; ++h) {
      if (ACTIVATION == 1) v[h] = max(v[h], vec4(0.0));
      if (ACTIVATION == 2) v[h] = mix(v[h] * 0.1, v[h], greaterThanEqual(v[h], vec4(0.0)));
    }
    for (int j = 0; j < 8; ++j) {
      int oc = ocb * 8 + j;
      if (oc >= p.out_c) break;
      uint pix = uint(oc) * out_plane + uint(oy * p.out_w + ox);
      float value = v[j >> 2][j & 3];
      if (HAS_RESIDUAL != 0) value += r[p.res_base + uint(n) * p.res_batch_stride + pix];
      y[p.out_base + uint(n) * p.out_batch_stride + pix] = value;
    }
  }
}
