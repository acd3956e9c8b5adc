#version 450
#extension GL_EXT_samplerless_texture_functions : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
// 2D convolution with the epilogue fused: y = act(conv(x) * scale + shift) + residual, or with
// the residual added before the activation (HAS_RESIDUAL 2, the other part of a conv whose
// input channels were split).
//
// Written for lavapipe, where loads, not arithmetic, set the speed: the input, weights, epilogue
// and residual are read through uniform texel buffers (texelFetch is one gather there, while a
// storage-buffer load with per-invocation addresses is a per-lane scalar loop), and each
// invocation holds a register tile of PX = 16 output pixels along x by 8 output channels, so
// every input value fetched feeds up to 24 multiply-adds and every weight 16 (on lavapipe 16
// pixels run faster than 8 or 32: bench/README.md). Stride and dilation are specialization
// constants: the input columns a tile row touches are then compile-time offsets, each fetched
// once per input row and shared by the kernel's columns (columns no tap uses, as between
// strided or widely dilated taps, are dropped by the compiler). Pixels are numbered flat (tile,
// row), so that rows whose width is not a multiple of a workgroup's 64 tiles leave no lanes idle.
// Activations are planar [n][c][h][w] (the input R32F) or packed [n][c / 4][h][w][4] (the
// input RGBA32F: one fetch brings four input channels), as ops::ChannelLayout; the residual has
// the output's layout.
// Weights are pre-packed as [oc_block][ic][ky][kx][8 oc] (zero-padded oc) and read as float4
// texels; the epilogue as [oc_block][scale 8][shift 8].
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int KERNEL = 3;
layout(constant_id = 1) const int ACTIVATION = 0;  // 0 none, 1 ReLU, 2 LeakyReLU(0.1)
layout(constant_id = 2) const int HAS_RESIDUAL = 0;  // 0 none, 1 after the activation, 2 before it
layout(constant_id = 3) const int STRIDE = 1;
layout(constant_id = 4) const int DILATION = 1;
// Output channels per invocation, in float4s: 2, or 1 for convs of at most 4 output channels.
layout(constant_id = 5) const int OC_VECS = 2;
layout(constant_id = 6) const int PACKED_IN = 0;
layout(constant_id = 7) const int PACKED_OUT = 0;

// Constants the host reads from the generated header and never sets (the shader's
// geometry, stated here once): specialization constants only so that they have names.
layout(constant_id = 8) const int PX = 16;  // output pixels of a row per invocation
const int TAPS = KERNEL * KERNEL;
// Input columns one tile row spans, from the first one its taps read.
const int SPAN = (PX - 1) * STRIDE + (KERNEL - 1) * DILATION + 1;
const int CHANNELS_PER_TEXEL = PACKED_IN != 0 ? 4 : 1;

layout(binding = 0) uniform textureBuffer x;  // R32F, or RGBA32F when PACKED_IN
layout(binding = 1) uniform textureBuffer w;  // RGBA32F
layout(binding = 2) uniform textureBuffer e;  // RGBA32F
// vec4s so that a packed output is stored a texel at a time; out_base, in floats, is then a
// multiple of 4.
layout(std430, binding = 3) writeonly buffer Output { vec4 y4[]; };
layout(binding = 4) uniform textureBuffer r;  // the output's layout: R32F, or RGBA32F when packed; may alias the output

#include "conv2d_params.glsl"

#include "activation.glsl"
#include "flush_denormal.glsl"

void main() {
  const int tiles_x = (p.out_w + PX - 1) / PX;
  const int tile = int(gl_GlobalInvocationID.x);
  const int oy = tile / tiles_x;
  const int ox0 = (tile - oy * tiles_x) * PX;
  const int n = int(gl_GlobalInvocationID.z) / p.oc_groups;
  const int ocb = int(gl_GlobalInvocationID.z) - n * p.oc_groups;
  if (oy >= p.out_h) return;

  // Clamp every fetch into the image so it stays in bounds on any device, and zero the padding.
  const int ix0 = ox0 * STRIDE - p.pad;
  int col[SPAN];
  bool col_in[SPAN];
  [[unroll]] for (int j = 0; j < SPAN; ++j) {
    int ix = ix0 + j;
    col_in[j] = ix >= 0 && ix < p.in_w;
    col[j] = clamp(ix, 0, p.in_w - 1);
  }

  // Packed weights come in blocks of 8 output channels; a 4-channel invocation reads one half.
  const int block8 = OC_VECS == 2 ? ocb : ocb >> 1;
  const int half0 = OC_VECS == 2 ? 0 : ocb & 1;

  vec4 acc[PX][OC_VECS];
  [[unroll]] for (int i = 0; i < PX; ++i)
    [[unroll]] for (int h = 0; h < OC_VECS; ++h) acc[i][h] = vec4(0.0);

  // Per step, CHANNELS_PER_TEXEL input channels: one texel of each input column.
  const int plane = p.in_h * p.in_w;
  const int in_item = p.in_base + n * p.in_batch_stride;
  const int wrow = p.w_base + block8 * p.in_c * TAPS * 2 + half0;
  for (int ic0 = 0; ic0 < p.in_c; ic0 += CHANNELS_PER_TEXEL) {
    const int in_plane = in_item + (ic0 / CHANNELS_PER_TEXEL) * plane;
    [[unroll]] for (int ky = 0; ky < KERNEL; ++ky) {
      int iy = oy * STRIDE - p.pad + ky * DILATION;
      bool row_in = iy >= 0 && iy < p.in_h;
      int row = in_plane + clamp(iy, 0, p.in_h - 1) * p.in_w;
      vec4 v[SPAN];
      [[unroll]] for (int j = 0; j < SPAN; ++j) {
        vec4 t = texelFetch(x, row + col[j]);
        v[j] = (row_in && col_in[j]) ? t : vec4(0.0);
      }
      [[unroll]] for (int c = 0; c < CHANNELS_PER_TEXEL; ++c) {
        const int widx = wrow + ((ic0 + c) * TAPS + ky * KERNEL) * 2;
        [[unroll]] for (int kx = 0; kx < KERNEL; ++kx) {
          vec4 wv[OC_VECS];
          [[unroll]] for (int h = 0; h < OC_VECS; ++h) wv[h] = texelFetch(w, widx + kx * 2 + h);
          [[unroll]] for (int i = 0; i < PX; ++i)
            [[unroll]] for (int h = 0; h < OC_VECS; ++h) acc[i][h] += v[i * STRIDE + kx * DILATION][c] * wv[h];
        }
      }
    }
  }

  const int ebase = p.e_base + block8 * 4 + half0;
  vec4 scale[OC_VECS], shift[OC_VECS];
  [[unroll]] for (int h = 0; h < OC_VECS; ++h) {
    scale[h] = texelFetch(e, ebase + h);
    shift[h] = texelFetch(e, ebase + 2 + h);
  }
  const int out_plane = p.out_h * p.out_w;
  const int oc0 = ocb * 4 * OC_VECS;
  const int out_n = p.out_base + n * p.out_batch_stride;
  const int res_n = p.res_base + n * p.res_batch_stride;
  [[unroll]] for (int i = 0; i < PX; ++i) {
    int ox = ox0 + i;
    if (ox >= p.out_w) break;
    const int pix = oy * p.out_w + ox;
    [[unroll]] for (int h = 0; h < OC_VECS; ++h) {
      const vec4 v = acc[i][h] * scale[h] + shift[h];
      if (PACKED_OUT != 0) {
        // A packed output is stored and its residual read a texel (four channels) at a time:
        // lavapipe stores per lane in a loop, each component of a vec4 in the same iteration, so
        // a texel store costs little more than a float store (bench/README.md). The
        // output's base and stride are then multiples of 4 floats; the residual's are in texels.
        if (oc0 + h * 4 >= p.out_c) break;
        const int texel = ((oc0 >> 2) + h) * out_plane + pix;
        vec4 value = v;
        if (HAS_RESIDUAL == 2) value += texelFetch(r, res_n + texel);
        if (ACTIVATION == 1) value = relu(value);
        if (ACTIVATION == 2) value = leaky_relu(value);
        if (HAS_RESIDUAL == 1) value += texelFetch(r, res_n + texel);
        y4[(out_n >> 2) + texel] = flush_denormal(value);
      } else {
        [[unroll]] for (int j = 0; j < 4; ++j) {
          int oc = oc0 + h * 4 + j;
          if (oc >= p.out_c) break;
          int at = oc * out_plane + pix;
          float value = v[j];
          if (HAS_RESIDUAL == 2) value += texelFetch(r, res_n + at).r;
          if (ACTIVATION == 1) value = relu(value);
          if (ACTIVATION == 2) value = leaky_relu(value);
          if (HAS_RESIDUAL == 1) value += texelFetch(r, res_n + at).r;
          y4[(out_n + at) >> 2][(out_n + at) & 3] = flush_denormal(value);
        }
      }
    }
  }
}
