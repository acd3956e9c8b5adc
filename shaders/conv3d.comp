#version 450
#extension GL_EXT_samplerless_texture_functions : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
// 3D convolution 3x3x3, padding 1, on label-major volumes [D][C][H][W] with the epilogue fused:
// y = act(conv(x) * scale + shift) + residual. Label-major layout keeps a run of labels
// contiguous, so a volume larger than one binding is processed in label chunks: the input is
// bound from label in_label_first, the output and residual from out_label_first.
//
// Same scheme as conv2d.comp, for lavapipe: input, weights, epilogue and residual are read
// through uniform texel buffers, and each invocation holds 16 output pixels along x by 8 output
// channels (4 for convs of at most 4 channels); the 18 input columns of a tile row are fetched
// once and shared by the 3 kernel columns. Pixels of a label are numbered flat (tile, row).
// Weights are pre-packed as [oc_block][ic][kd][ky][kx][8 oc] and read as float4 texels.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int ACTIVATION = 0;  // 0 none, 1 ReLU
layout(constant_id = 1) const int HAS_RESIDUAL = 0;
// Output channels per invocation, in float4s: 2, or 1 for convs of at most 4 output channels.
layout(constant_id = 2) const int OC_VECS = 2;

// Constants the host reads from the generated header and never sets (the shader's
// geometry, stated here once): specialization constants only so that they have names.
// 1: the input packed [label][c / 4][h][w][4] (RGBA32F, one fetch brings four input
// channels, ops::ChannelLayout::Packed4), 0: planar [label][c][h][w] (R32F).
layout(constant_id = 3) const int PACKED_IN = 0;
layout(constant_id = 4) const int PX = 16;  // output pixels of a row per invocation
const int SPAN = PX + 2;
const int CHANNELS_PER_TEXEL = PACKED_IN != 0 ? 4 : 1;

layout(binding = 0) uniform textureBuffer x;  // R32F, or RGBA32F when PACKED_IN
layout(binding = 1) uniform textureBuffer w;  // RGBA32F
layout(binding = 2) uniform textureBuffer e;  // RGBA32F
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(binding = 4) uniform textureBuffer r;  // R32F; may alias the output

#include "conv3d_params.glsl"

#include "activation.glsl"
#include "flush_denormal.glsl"

void main() {
  const int tiles_x = (p.w + PX - 1) / PX;
  const int tile = int(gl_GlobalInvocationID.x);
  const int oy = tile / tiles_x;
  const int ox0 = (tile - oy * tiles_x) * PX;
  const int zl = int(gl_GlobalInvocationID.z) / p.oc_groups;
  const int ocb = int(gl_GlobalInvocationID.z) - zl * p.oc_groups;
  const int od = p.first_label + zl;
  if (oy >= p.h) return;

  // Clamp every fetch into the plane so it stays in bounds on any device, and zero the padding.
  int col[SPAN];
  bool col_in[SPAN];
  [[unroll]] for (int j = 0; j < SPAN; ++j) {
    int ix = ox0 - 1 + j;
    col_in[j] = ix >= 0 && ix < p.w;
    col[j] = clamp(ix, 0, p.w - 1);
  }

  // Packed weights come in blocks of 8 output channels; a 4-channel invocation reads one half.
  const int block8 = OC_VECS == 2 ? ocb : ocb >> 1;
  const int half0 = OC_VECS == 2 ? 0 : ocb & 1;

  vec4 acc[PX][OC_VECS];
  [[unroll]] for (int i = 0; i < PX; ++i)
    [[unroll]] for (int h = 0; h < OC_VECS; ++h) acc[i][h] = vec4(0.0);

  const int plane = p.h * p.w;
  const int wblock = p.w_base + block8 * p.in_c * 27 * 2 + half0;
  for (int kd = 0; kd < 3; ++kd) {
    int id = od - 1 + kd;
    if (id < 0 || id >= p.depth) continue;  // the same for the whole workgroup
    // Per step, CHANNELS_PER_TEXEL input channels: one texel of each input column.
    int in_plane = p.in_base + (id - p.in_label_first) * (p.in_c / CHANNELS_PER_TEXEL) * plane;
    for (int ic0 = 0; ic0 < p.in_c; ic0 += CHANNELS_PER_TEXEL, in_plane += plane) {
      [[unroll]] for (int ky = 0; ky < 3; ++ky) {
        int iy = oy - 1 + ky;
        bool row_in = iy >= 0 && iy < p.h;
        int row = in_plane + clamp(iy, 0, p.h - 1) * p.w;
        vec4 v[SPAN];
        [[unroll]] for (int j = 0; j < SPAN; ++j) {
          vec4 t = texelFetch(x, row + col[j]);
          v[j] = (row_in && col_in[j]) ? t : vec4(0.0);
        }
        [[unroll]] for (int c = 0; c < CHANNELS_PER_TEXEL; ++c) {
          const int widx = wblock + kd * 9 * 2 + (ic0 + c) * 27 * 2;
          [[unroll]] for (int kx = 0; kx < 3; ++kx) {
            vec4 wv[OC_VECS];
            [[unroll]] for (int hv = 0; hv < OC_VECS; ++hv) wv[hv] = texelFetch(w, widx + (ky * 3 + kx) * 2 + hv);
            [[unroll]] for (int i = 0; i < PX; ++i)
              [[unroll]] for (int hv = 0; hv < OC_VECS; ++hv) acc[i][hv] += v[i + kx][c] * wv[hv];
          }
        }
      }
    }
  }

  const int ebase = p.e_base + block8 * 4 + half0;
  vec4 scale[OC_VECS], shift[OC_VECS];
  [[unroll]] for (int hv = 0; hv < OC_VECS; ++hv) {
    scale[hv] = texelFetch(e, ebase + hv);
    shift[hv] = texelFetch(e, ebase + 2 + hv);
  }
  const int out_label = (od - p.out_label_first) * p.out_c * plane;
  const int oc0 = ocb * 4 * OC_VECS;
  [[unroll]] for (int i = 0; i < PX; ++i) {
    int ox = ox0 + i;
    if (ox >= p.w) break;
    [[unroll]] for (int hv = 0; hv < OC_VECS; ++hv) {
      vec4 v = acc[i][hv] * scale[hv] + shift[hv];
      if (ACTIVATION == 1) v = relu(v);
      [[unroll]] for (int j = 0; j < 4; ++j) {
        int oc = oc0 + hv * 4 + j;
        if (oc >= p.out_c) break;
        int idx = out_label + oc * plane + oy * p.w + ox;
        float value = v[j];
        if (HAS_RESIDUAL != 0) value += texelFetch(r, p.res_base + idx).r;
        y[p.out_base + idx] = flush_denormal(value);
      }
    }
  }
}
