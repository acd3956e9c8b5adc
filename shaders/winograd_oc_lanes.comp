#version 450
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle : require
// Winograd F(2x2, 3x3) convolution with the lanes of a subgroup over output channels, for CPU
// devices (lavapipe), where it runs 1.5-2.6x faster than the pixel-lane kernels at 16 lanes
// (conv2d_winograd.comp, conv3d_winograd.comp; bench/README.md, "Issue 22"). 2D (DEPTH_TAPS 1: each item a map) or
// 3x3x3 (DEPTH_TAPS 3: Winograd over h and w, a direct sum over the depth taps, padding 1
// along the items), with the epilogue fused: y = act(conv * scale + shift), a residual added
// before the activation (HAS_RESIDUAL 2) or after it (1). HAS_RESIDUAL 3 (3x3x3 only) adds one of
// three label-independent maps before the activation, the reference-feature part of DPSNet's
// dres0, whose input channels were split: the residual holds the maps for interior labels,
// for label 0 and for the last label (whose zero padding along the labels drops a depth tap).
//
// A subgroup of S lanes (S = SUBGROUP, 8 or 16) computes S 2x2 output tiles for
// S x OC_BLOCKS output channels. Per step of 4 input channels (one RGBA32F texel) each lane
// fetches the 4x4 input patch of its own tile and transforms it (V = B^T x B): the transform
// is done once per tile, not once per lane. Each lane also fetches the transformed weights of its own output
// channel for the 16 Winograd points (a float4 of 4 input channels each); all fetches come
// before the arithmetic (lavapipe's texelFetch is a call, around which every live vector
// register is spilled). Then for each point q and tile t, subgroupShuffle with a constant lane
// (one permute) broadcasts tile t's V_q to every lane, which multiply-accumulates it with its
// weights: 16 x S x OC_BLOCKS accumulators per lane, transformed back (A^T M A) in the
// epilogue.
//
// Tiles lie in a d-strided pattern for dilation d (as in conv2d_winograd.comp): tile column c
// starts at x0 = (c / d) * 2d + c % d, tile row r at y0 = (r / d) * 2d + r % d, tile t of an
// item at (r, c) = (t / tiles_x, t % tiles_x). A workgroup is 16 invocations: 16 / S subgroups,
// each with its own S tiles. Activations are planar [item][c][h][w] (R32F) or packed
// [item][c / 4][h][w][4] (RGBA32F); the residual has the output's layout. Weights are packed as
// [16 q][depth tap][in texels][oc_pad][4 ic] (ConvLayout::WinogradOcLanes), the epilogue as
// conv_common's [oc_block][scale 8][shift 8].
layout(local_size_x = 16, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int SUBGROUP = 8;
layout(constant_id = 1) const int ACTIVATION = 0;  // 0 none, 1 ReLU, 2 LeakyReLU(0.1)
layout(constant_id = 2) const int HAS_RESIDUAL = 0;  // 0 none, 1 after, 2 before, 3 label maps
layout(constant_id = 3) const int DILATION = 1;
layout(constant_id = 4) const int DEPTH_TAPS = 1;
layout(constant_id = 5) const int PACKED_IN = 1;
layout(constant_id = 6) const int PACKED_OUT = 1;
// Blocks of SUBGROUP output channels per lane: 2 feeds each broadcast input value to two
// multiply-adds (bench/README.md has the measurements).
layout(constant_id = 7) const int OC_BLOCKS = 2;

layout(binding = 0) uniform samplerBuffer x;  // R32F, or RGBA32F when PACKED_IN
layout(binding = 1) uniform samplerBuffer u;  // RGBA32F
layout(binding = 2) uniform samplerBuffer e;  // RGBA32F
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(binding = 4) uniform samplerBuffer r;  // R32F; may alias the output

layout(push_constant) uniform Params {
  int in_base, out_base, res_base, u_base, e_base;  // in texels / floats of each binding
  int in_c, in_h, in_w, out_c, out_h, out_w, pad;
  int in_item_stride, out_item_stride, res_item_stride;  // in texels of x, floats of y and r
  int tiles_x, tiles, oc_pad;
  // Output item o (of this dispatch) reads input item o + in_item_shift + tap - DEPTH_TAPS / 2
  // when that lies in [0, in_items).
  int in_item_shift, in_items;
  int first_item, items;  // this dispatch's first output item among all, and their number (label maps)
} p;

#include "flush_denormal.glsl"

int out_index(int oc, int oy, int ox) {
  const int pix = oy * p.out_w + ox;
  return PACKED_OUT != 0 ? ((oc >> 2) * p.out_h * p.out_w + pix) * 4 + (oc & 3) : oc * p.out_h * p.out_w + pix;
}

void main() {
  const int lane = int(gl_SubgroupInvocationID);
  int ocs[OC_BLOCKS];
  [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) ocs[b] = (int(gl_WorkGroupID.x) * OC_BLOCKS + b) * SUBGROUP + lane;
  const int t0 = int(gl_WorkGroupID.y) * 16 + int(gl_SubgroupID) * SUBGROUP;
  const int o = int(gl_WorkGroupID.z);
  const int plane = p.in_h * p.in_w;

  // This lane's tile, for the transform (past the last tile: clamped, never stored).
  const int t = min(t0 + lane, p.tiles - 1);
  const int tr = t / p.tiles_x, tc = t - tr * p.tiles_x;
  const int y0 = (tr / DILATION) * 2 * DILATION + tr % DILATION;
  const int x0 = (tc / DILATION) * 2 * DILATION + tc % DILATION;
  int pix[4][4];
  bool inside[4][4];
  [[unroll]] for (int j = 0; j < 4; ++j)
    [[unroll]] for (int k = 0; k < 4; ++k) {
      const int iy = y0 - p.pad + j * DILATION, ix = x0 - p.pad + k * DILATION;
      inside[j][k] = iy >= 0 && iy < p.in_h && ix >= 0 && ix < p.in_w;
      pix[j][k] = clamp(iy, 0, p.in_h - 1) * p.in_w + clamp(ix, 0, p.in_w - 1);
    }

  float acc[16][SUBGROUP][OC_BLOCKS];
  [[unroll]] for (int q = 0; q < 16; ++q)
    [[unroll]] for (int s = 0; s < SUBGROUP; ++s)
      [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) acc[q][s][b] = 0.0;

  const int in_texels = (p.in_c + 3) / 4;
  [[unroll]] for (int tap = 0; tap < DEPTH_TAPS; ++tap) {
    const int item = o + p.in_item_shift + tap - DEPTH_TAPS / 2;
    if (item < 0 || item >= p.in_items) continue;
    const int item_base = p.in_base + item * p.in_item_stride;
    const int urow = p.u_base + tap * in_texels * p.oc_pad + ocs[0];
    for (int c4 = 0; c4 < in_texels; ++c4) {
      vec4 d[4][4], w[16][OC_BLOCKS];
      if (PACKED_IN != 0) {
        const int base = item_base + c4 * plane;
        [[unroll]] for (int j = 0; j < 4; ++j)
          [[unroll]] for (int k = 0; k < 4; ++k) d[j][k] = texelFetch(x, base + pix[j][k]);
      } else {
        [[unroll]] for (int ch = 0; ch < 4; ++ch) {
          const int base = item_base + min(c4 * 4 + ch, p.in_c - 1) * plane;
          [[unroll]] for (int j = 0; j < 4; ++j)
            [[unroll]] for (int k = 0; k < 4; ++k) d[j][k][ch] = texelFetch(x, base + pix[j][k]).r;
        }
      }
      [[unroll]] for (int q = 0; q < 16; ++q)
        [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
          w[q][b] = texelFetch(u, urow + c4 * p.oc_pad + q * DEPTH_TAPS * in_texels * p.oc_pad + b * SUBGROUP);
      [[unroll]] for (int j = 0; j < 4; ++j)
        [[unroll]] for (int k = 0; k < 4; ++k) {
          if (!inside[j][k]) d[j][k] = vec4(0.0);
          // Channels past in_c of a planar input (its weights are zero, but its fetch is not).
          if (PACKED_IN == 0 && c4 * 4 + 3 >= p.in_c)
            [[unroll]] for (int ch = 1; ch < 4; ++ch)
              if (c4 * 4 + ch >= p.in_c) d[j][k][ch] = 0.0;
        }
      // V = B^T d B: along y, then along x.
      vec4 b[4][4], v[16];
      [[unroll]] for (int k = 0; k < 4; ++k) {
        b[0][k] = d[0][k] - d[2][k];
        b[1][k] = d[1][k] + d[2][k];
        b[2][k] = d[2][k] - d[1][k];
        b[3][k] = d[1][k] - d[3][k];
      }
      [[unroll]] for (int i = 0; i < 4; ++i) {
        v[i * 4 + 0] = b[i][0] - b[i][2];
        v[i * 4 + 1] = b[i][1] + b[i][2];
        v[i * 4 + 2] = b[i][2] - b[i][1];
        v[i * 4 + 3] = b[i][1] - b[i][3];
      }
      [[unroll]] for (int q = 0; q < 16; ++q)
        [[unroll]] for (int s = 0; s < SUBGROUP; ++s) {
          const vec4 vs = subgroupShuffle(v[q], s);
          [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
            acc[q][s][b] =
                fma(vs.w, w[q][b].w, fma(vs.z, w[q][b].z, fma(vs.y, w[q][b].y, fma(vs.x, w[q][b].x, acc[q][s][b]))));
        }
    }
  }

  [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) {
  const int oc = ocs[b];
  if (oc >= p.out_c) break;
  const vec4 scale4 = texelFetch(e, p.e_base + (oc >> 3) * 4 + ((oc >> 2) & 1));
  const vec4 shift4 = texelFetch(e, p.e_base + (oc >> 3) * 4 + 2 + ((oc >> 2) & 1));
  const float scale = scale4[oc & 3], shift = shift4[oc & 3];
  const int out_n = p.out_base + o * p.out_item_stride;
  const int label = p.first_item + o;
  const int map = label == 0 ? 1 : label == p.items - 1 ? 2 : 0;
  const int res_n = p.res_base + (HAS_RESIDUAL == 3 ? map * p.res_item_stride : o * p.res_item_stride);
  [[unroll]] for (int s = 0; s < SUBGROUP; ++s) {
    const int ts = t0 + s;
    if (ts >= p.tiles) break;
    const int sr = ts / p.tiles_x, sc = ts - sr * p.tiles_x;
    const int sy = (sr / DILATION) * 2 * DILATION + sr % DILATION;
    const int sx = (sc / DILATION) * 2 * DILATION + sc % DILATION;
    // A^T M A: rows first, then columns.
    float m0[4], m1[4];
    [[unroll]] for (int c = 0; c < 4; ++c) {
      m0[c] = acc[c][s][b] + acc[4 + c][s][b] + acc[8 + c][s][b];
      m1[c] = acc[4 + c][s][b] - acc[8 + c][s][b] - acc[12 + c][s][b];
    }
    float out_tile[2][2];
    out_tile[0][0] = m0[0] + m0[1] + m0[2];
    out_tile[0][1] = m0[1] - m0[2] - m0[3];
    out_tile[1][0] = m1[0] + m1[1] + m1[2];
    out_tile[1][1] = m1[1] - m1[2] - m1[3];
    [[unroll]] for (int ry = 0; ry < 2; ++ry) {
      const int oy = sy + ry * DILATION;
      if (oy >= p.out_h) break;
      [[unroll]] for (int rx = 0; rx < 2; ++rx) {
        const int ox = sx + rx * DILATION;
        if (ox >= p.out_w) break;
        const int at = out_index(oc, oy, ox);
        float value = out_tile[ry][rx] * scale + shift;
        if (HAS_RESIDUAL >= 2) value += texelFetch(r, res_n + at).r;
        if (ACTIVATION == 1) value = max(value, 0.0);
        if (ACTIVATION == 2) value = value >= 0.0 ? value : value * 0.1;
        if (HAS_RESIDUAL == 1) value += texelFetch(r, res_n + at).r;
        y[out_n + at] = flush_denormal(value);
      }
    }
  }
}
}
