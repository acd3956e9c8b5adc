#version 450
#extension GL_EXT_samplerless_texture_functions : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
// 3x3x3 convolution, padding 1, on label-major volumes [D][C][H][W], with the epilogue fused:
// y = act(conv(x) * scale + shift) + residual; label chunks as in conv3d.comp (the input is
// bound from label in_label_first, the output and residual from out_label_first).
// With HAS_RESIDUAL = 2 a per-label-independent map is added before the activation instead,
// y = act(conv(x) * scale + shift + map): the reference-feature part of DPSNet's dres0, whose
// input channels were split. The map holds three [out_c][h][w] planes: for interior labels, for
// label 0 and for label depth - 1 (whose zero padding along the labels drops a depth tap).
//
// Winograd F(2x2, 3x3) over h and w (the scheme of conv2d_winograd.comp at dilation 1: each
// invocation holds a strip of TILES 2x2 output tiles along x by 8 output channels) and a direct
// sum over the 3 depth taps: per depth tap and input channel, the 4 x (2 * TILES + 2) input
// points are fetched and transformed, then multiplied point-wise with that tap's transformed
// weights. Weights are packed as [oc_block][ic][kd][16 points][8 oc], read as float4 texels.
// An invocation computes OC_BLOCKS such blocks, so that each input fetch and transform serves
// 8 * OC_BLOCKS output channels.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

// 0 none, 1 ReLU (winograd_store.glsl also has 2, LeakyReLU(0.1), which conv3d never takes)
layout(constant_id = 0) const int ACTIVATION = 0;
layout(constant_id = 1) const int HAS_RESIDUAL = 0;  // 0 none, 1 after the activation, 2 map before it
layout(constant_id = 2) const int TILES = 4;  // 2x2 tiles per invocation, along x
// Channel layouts of each label, as in conv2d_winograd.comp: planar [c][h][w] or packed
// [c / 4][h][w][4 channels], read four channels per RGBA32F texel. The residual has the
// output's layout.
layout(constant_id = 3) const int PACKED_IN = 0;
layout(constant_id = 4) const int PACKED_OUT = 0;
layout(constant_id = 5) const int OC_BLOCKS = 1;  // blocks of 8 output channels per invocation

// Texels of one input channel's weights in a block: 16 points x 2 halves, for each of 3 depth taps.
const int W_CHANNEL_TEXELS = 96;
#include "winograd_interface.glsl"

#include "conv3d_params.glsl"

// Index of (channel, y, x) within one label of the output (and residual) in its layout.
int out_index(int oc, int oy, int ox) {
  int pix = oy * p.w + ox;
  return PACKED_OUT != 0 ? ((oc >> 2) * p.h * p.w + pix) * 4 + (oc & 3) : oc * p.h * p.w + pix;
}

#include "activation.glsl"
#include "flush_denormal.glsl"

// Where winograd_store.glsl puts point (ry, rx) of tile t.
#define WINOGRAD_OY(ry) (y0 + (ry))
#define WINOGRAD_OX(t, rx) (x0 + 2 * (t) + (rx))
#define WINOGRAD_OUT_H p.h
#define WINOGRAD_OUT_W p.w

void main() {
  const int inv = int(gl_GlobalInvocationID.x);
  const int ty = inv / p.strips_x;
  const int s = inv - ty * p.strips_x;
  const int y0 = 2 * ty;
  const int x0 = 2 * TILES * s;
  const int zl = int(gl_GlobalInvocationID.z) / p.oc_groups;
  const int ocb = (int(gl_GlobalInvocationID.z) - zl * p.oc_groups) * OC_BLOCKS;  // first block
  const int od = p.first_label + zl;
  if (y0 >= p.h || x0 >= p.w) return;

  // Clamp every fetch into the plane so it stays in bounds on any device, and zero the padding.
  int col[COLS];
  bool col_in[COLS];
  [[unroll]] for (int k = 0; k < COLS; ++k) {
    int ix = x0 - 1 + k;
    col_in[k] = ix >= 0 && ix < p.w;
    col[k] = clamp(ix, 0, p.w - 1);
  }
  int row[4];
  bool row_in[4];
  [[unroll]] for (int j = 0; j < 4; ++j) {
    int iy = y0 - 1 + j;
    row_in[j] = iy >= 0 && iy < p.h;
    row[j] = clamp(iy, 0, p.h - 1) * p.w;
  }

  vec4 acc[TILES][16][OC_VECS];
  [[unroll]] for (int t = 0; t < TILES; ++t)
    [[unroll]] for (int q = 0; q < 16; ++q)
      [[unroll]] for (int h = 0; h < OC_VECS; ++h) acc[t][q][h] = vec4(0.0);

  const int plane = p.h * p.w;
  for (int kd = 0; kd < 3; ++kd) {
    int id = od - 1 + kd;
    if (id < 0 || id >= p.depth) continue;  // the same for the whole workgroup
    int in_plane = p.in_base + (id - p.in_label_first) * (p.in_c / IC_PER_TEXEL) * plane;
    // The weights of block ocb + b at this tap start at texel wbase[b] (see winograd_accumulate.glsl).
    int wbase[OC_BLOCKS];
    [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
      wbase[b] = p.w_base + (ocb + b) * p.in_c * W_CHANNEL_TEXELS + kd * 32;
    for (int g = 0; g < p.in_c; g += IC_PER_TEXEL, in_plane += plane) {
      #include "winograd_accumulate.glsl"
    }
  }

  #include "winograd_scale_shift.glsl"
  const int out_n = p.out_base + (od - p.out_label_first) * p.out_c * plane;
  const int map = od == 0 ? 1 : (od == p.depth - 1 ? 2 : 0);
  const int res_n = p.res_base + (HAS_RESIDUAL == 2 ? map : od - p.out_label_first) * p.out_c * plane;
  #include "winograd_store.glsl"
}
