#version 450
// 3D convolution 3x3x3, padding 1, on label-major volumes [D][C][H][W] with the epilogue fused:
// y = act(conv(x) * scale + shift) + residual. Label-major layout keeps a run of labels
// contiguous, so a volume larger than one binding is processed in label chunks: the input is
// bound from label in_label_first, the output and residual from out_label_first.
// Each invocation computes 4 output pixels along x for 8 output channels.
// Weights are pre-packed as [oc_block][ic][kd][ky][kx][8 oc].
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int ACTIVATION = 0;  // 0 none, 1 ReLU
layout(constant_id = 1) const int HAS_RESIDUAL = 0;

const int PX = 4;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Weights { vec4 w[]; };
layout(std430, binding = 2) readonly buffer Epilogue { vec4 e[]; };
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(std430, binding = 4) readonly buffer Residual { float r[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base, res_base;
  uint w_base, e_base;  // in vec4 units
  int in_c, out_c, depth, h, w;
  int first_label;      // absolute output label of this dispatch's z = 0
  int in_label_first;   // absolute label stored at in_base
  int out_label_first;  // absolute label stored at out_base / res_base
  int oc_blocks;
} p;

void main() {
  int ox0 = int(gl_GlobalInvocationID.x) * PX;
  int oy = int(gl_GlobalInvocationID.y);
  int zl = int(gl_GlobalInvocationID.z) / p.oc_blocks;
  int ocb = int(gl_GlobalInvocationID.z) - zl * p.oc_blocks;
  int od = p.first_label + zl;
  if (ox0 >= p.w || oy >= p.h) return;

  vec4 acc_lo[PX], acc_hi[PX];
  for (int i = 0; i < PX; ++i) { acc_lo[i] = vec4(0.0); acc_hi[i] = vec4(0.0); }

  uint plane = uint(p.h * p.w);
  int wbase = int(p.w_base) + ocb * p.in_c * 27 * 2;
  for (int kd = 0; kd < 3; ++kd) {
    int id = od - 1 + kd;
    if (id < 0 || id >= p.depth) continue;
    uint label_base = p.in_base + uint(id - p.in_label_first) * uint(p.in_c) * plane;
    for (int ic = 0; ic < p.in_c; ++ic) {
      uint in_plane = label_base + uint(ic) * plane;
      for (int ky = 0; ky < 3; ++ky) {
        int iy = oy - 1 + ky;
        if (iy < 0 || iy >= p.h) continue;
        uint row = in_plane + uint(iy * p.w);
        for (int kx = 0; kx < 3; ++kx) {
          int widx = wbase + (((ic * 3 + kd) * 3 + ky) * 3 + kx) * 2;
          vec4 w_lo = w[widx];
          vec4 w_hi = w[widx + 1];
          int ix0 = ox0 - 1 + kx;
          for (int i = 0; i < PX; ++i) {
            int ix = ix0 + i;
            float v = (ix >= 0 && ix < p.w) ? x[row + uint(ix)] : 0.0;
            acc_lo[i] += v * w_lo;
            acc_hi[i] += v * w_hi;
          }
        }
      }
    }
  }

  vec4 scale_lo = e[p.e_base + uint(ocb * 4 + 0)], scale_hi = e[p.e_base + uint(ocb * 4 + 1)];
  vec4 shift_lo = e[p.e_base + uint(ocb * 4 + 2)], shift_hi = e[p.e_base + uint(ocb * 4 + 3)];
  uint out_label = uint(od - p.out_label_first) * uint(p.out_c) * plane;
  for (int i = 0; i < PX; ++i) {
    int ox = ox0 + i;
    if (ox >= p.w) break;
    vec4 v[2];
    v[0] = acc_lo[i] * scale_lo + shift_lo;
    v[1] = acc_hi[i] * scale_hi + shift_hi;
    if (ACTIVATION == 1) { v[0] = max(v[0], vec4(0.0)); v[1] = max(v[1], vec4(0.0)); }
    for (int j = 0; j < 8; ++j) {
      int oc = ocb * 8 + j;
      if (oc >= p.out_c) break;
      uint idx = out_label + uint(oc) * plane + uint(oy * p.w + ox);
      float value = v[j >> 2][j & 3];
      if (HAS_RESIDUAL != 0) value += r[p.res_base + idx];
      y[p.out_base + idx] = value;
    }
  }
}
