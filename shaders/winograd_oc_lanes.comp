#version 450
#extension GL_EXT_samplerless_texture_functions : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle : require
// Winograd F(2x2, 3x3) or F(4x4, 3x3) convolution (TILE 2 or 4) with the lanes of a subgroup
// over output channels, for CPU devices (lavapipe), where it runs faster than the pixel-lane
// kernels (conv2d_winograd.comp, conv3d_winograd.comp; bench/README.md). Which tile and weight
// order each CPU device takes, if any, is ops/conv_kernels.cpp's table. 2D (depth_taps 1: each
// item a map) or 3x3x3 (depth_taps 3: Winograd over h and w, a direct sum over the depth taps,
// padding 1 along the items), with the epilogue fused: y = act(conv * scale + shift), a
// residual added before the activation (has_residual 2) or after it (1). has_residual 3 (3x3x3
// only) adds one of three label-independent maps before the activation, the reference-feature
// part of DPSNet's dres0, whose input channels were split: the residual holds the maps for
// interior labels, for label 0 and for the last label (whose zero padding along the labels
// drops a depth tap).
//
// A subgroup of S lanes (S = SUBGROUP, 8 or 16) computes S output tiles of TILE x TILE for
// S x OC_BLOCKS output channels. Per step of 4 input channels (one RGBA32F texel) each lane
// fetches the N x N input patch (N = TILE + 2) of its own tile and transforms it
// (V = B^T x B): the transform is done once per tile, not once per lane. Then for each point q
// the lane fetches the transformed weights of its own output channels (a float4 of 4 input
// channels per block), and for each tile t, subgroupShuffle with a constant lane (one permute)
// broadcasts tile t's V_q to every lane, which multiply-accumulates it with those weights:
// N^2 x S x OC_BLOCKS accumulators per lane, transformed back (A^T M A) in the epilogue. The
// accumulators (1152 vectors at F(4x4), 16 lanes) live in memory whatever the loop order, so
// lavapipe's texelFetch, a call around which live vector registers are spilled, costs little
// inside the loop, and fetching each point's weights next to its multiplies can beat fetching
// all points' weights first: WEIGHTS_FIRST picks the order (bench/README.md).
//
// Tiles lie in a d-strided pattern for dilation d (as in conv2d_winograd.comp): tile column c
// starts at x0 = (c / d) * TILE d + c % d, tile row r at y0 = (r / d) * TILE d + r % d, tile t
// of an item at (r, c) = (t / tiles_x, t % tiles_x). A workgroup is 16 invocations: 16 / S
// subgroups, each with its own S tiles. Activations are planar [item][c][h][w] (R32F) or packed
// [item][c / 4][h][w][4] (RGBA32F); the residual has the output's layout. Weights are packed as
// [N^2 q][depth tap][in texels][oc_pad][4 ic] (ConvLayout::WinogradOcLanes and
// WinogradOcLanes4x4), the epilogue as conv_common's [oc_block][scale 8][shift 8].
layout(local_size_x = 16, local_size_y = 1, local_size_z = 1) in;

// Specialization constants shape the inner loop and the stores; the depth taps (2D or 3x3x3),
// the epilogue's choices (activation, residual) and the dilation are push constants, so that
// one pipeline serves every conv of a network, 2D and 3D, all of whose activations are packed:
// lavapipe spends a long time in NIR passes on each F(4x4) pipeline in every process, and far
// longer in LLVM the first time (then kept in Mesa's disk cache). The output layout is a
// specialization constant because lavapipe runs both sides of a branch: with it a push
// constant, a packed output would also pay for the planar path's per-float stores.
layout(constant_id = 0) const int SUBGROUP = 8;
layout(constant_id = 1) const int PACKED_IN = 1;
// Blocks of SUBGROUP output channels per lane: 2 feeds each broadcast input value to two
// multiply-adds (bench/README.md).
layout(constant_id = 2) const int OC_BLOCKS = 2;
// Outputs per tile side: F(2x2, 3x3) or F(4x4, 3x3). F(4x4) does 36 multiply-adds per 16
// outputs where F(2x2) does 16 per 4 (4x and 2.25x fewer than direct convolution).
layout(constant_id = 3) const int TILE = 2;
// 1: the output (and residual) packed [item][c / 4][h][w][4], 0: planar [item][c][h][w].
layout(constant_id = 4) const int PACKED_OUT = 1;
// 1: each step of 4 input channels fetches the weights of all its points before the first
// multiply-add, 0: each point's next to its multiply-adds. Which is faster depends on the
// driver's code generation, so ops/conv_kernels.cpp's table picks it per driver.
layout(constant_id = 5) const int WEIGHTS_FIRST = 0;
const int N = TILE + 2;  // input tile side
const int POINTS = N * N;

layout(binding = 0) uniform textureBuffer x;  // R32F, or RGBA32F when PACKED_IN
layout(binding = 1) uniform textureBuffer u;  // RGBA32F
layout(binding = 2) uniform textureBuffer e;  // RGBA32F
// vec4s so that a packed F(4x4) output is stored a texel at a time (see the epilogue);
// out_base, in floats, is then a multiple of 4.
layout(std430, binding = 3) writeonly buffer Output { vec4 y4[]; };
layout(binding = 4) uniform textureBuffer r;  // the output's layout: R32F, or RGBA32F when packed; may alias the output

layout(push_constant) uniform Params {
  int in_base, out_base, res_base, u_base, e_base;  // in texels / floats of each binding
  int in_c, in_h, in_w, out_c, out_h, out_w, pad;
  int in_item_stride, out_item_stride, res_item_stride;  // in texels of x, floats of y and r
  int tiles_x, tiles, oc_pad;
  // Output item o (of this dispatch) reads input item o + in_item_shift + tap - depth_taps / 2
  // when that lies in [0, in_items).
  int depth_taps;  // 1 (2D) or 3 (3x3x3)
  int in_item_shift, in_items;
  int first_item, items;  // this dispatch's first output item among all, and their number (label maps)
  int activation;    // 0 none, 1 ReLU, 2 LeakyReLU(0.1)
  int has_residual;  // 0 none, 1 after the activation, 2 before it, 3 label maps before it
  int dilation;
} p;

#include "activation.glsl"
#include "flush_denormal.glsl"


// The epilogue after scale and shift: the residual before the activation (has_residual 2, 3)
// or after it (1).
vec4 finish(vec4 value, vec4 residual) {
  if (p.has_residual >= 2) value += residual;
  if (p.activation == 1) value = relu(value);
  if (p.activation == 2) value = leaky_relu(value);
  if (p.has_residual == 1) value += residual;
  return value;
}

// Input transform of one line of N = TILE + 2 values: B^T d.
void input_transform(inout vec4 l[6]) {
  if (TILE == 2) {
    const vec4 v0 = l[0] - l[2], v1 = l[1] + l[2], v2 = l[2] - l[1], v3 = l[1] - l[3];
    l[0] = v0, l[1] = v1, l[2] = v2, l[3] = v3;
  } else {
    const vec4 a = l[4] - 4.0 * l[2], b = l[3] - 4.0 * l[1];  // F(4x4, 3x3) (Lavin and Gray)
    const vec4 c = l[4] - l[2], e = 2.0 * (l[3] - l[1]);
    const vec4 v0 = 4.0 * l[0] - 5.0 * l[2] + l[4], v5 = 4.0 * l[1] - 5.0 * l[3] + l[5];
    l[1] = a + b, l[2] = a - b, l[3] = c + e, l[4] = c - e;
    l[0] = v0, l[5] = v5;
  }
}

// Output transform of one line of N values: A^T m, TILE outputs.
void output_transform(inout float l[6]) {
  if (TILE == 2) {
    const float o0 = l[0] + l[1] + l[2], o1 = l[1] - l[2] - l[3];
    l[0] = o0, l[1] = o1;
  } else {
    const float s = l[1] + l[2], t = l[1] - l[2], u = l[3] + l[4], v = l[3] - l[4];
    l[0] = l[0] + s + u, l[1] = t + 2.0 * v, l[2] = s + 4.0 * u, l[3] = t + 8.0 * v + l[5];
  }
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
  const int dilation = p.dilation;
  const int y0 = (tr / dilation) * TILE * dilation + tr % dilation;
  const int x0 = (tc / dilation) * TILE * dilation + tc % dilation;
  int pix[6][6];
  bool inside[6][6];
  [[unroll]] for (int j = 0; j < N; ++j)
    [[unroll]] for (int k = 0; k < N; ++k) {
      const int iy = y0 - p.pad + j * dilation, ix = x0 - p.pad + k * dilation;
      inside[j][k] = iy >= 0 && iy < p.in_h && ix >= 0 && ix < p.in_w;
      pix[j][k] = clamp(iy, 0, p.in_h - 1) * p.in_w + clamp(ix, 0, p.in_w - 1);
    }

  float acc[36][SUBGROUP][OC_BLOCKS];
  [[unroll]] for (int q = 0; q < POINTS; ++q)
    [[unroll]] for (int s = 0; s < SUBGROUP; ++s)
      [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) acc[q][s][b] = 0.0;

  const int in_texels = (p.in_c + 3) / 4;
  // The depth taps whose input item lies in [0, in_items).
  const int first_input = o + p.in_item_shift - p.depth_taps / 2;
  const int tap_end = min(p.depth_taps, p.in_items - first_input);
  for (int tap = max(0, -first_input); tap < tap_end; ++tap) {
    const int item = first_input + tap;
    const int item_base = p.in_base + item * p.in_item_stride;
    const int urow = p.u_base + tap * in_texels * p.oc_pad + ocs[0];
    for (int c4 = 0; c4 < in_texels; ++c4) {
      vec4 d[6][6];
      if (PACKED_IN != 0) {
        const int base = item_base + c4 * plane;
        [[unroll]] for (int j = 0; j < N; ++j)
          [[unroll]] for (int k = 0; k < N; ++k) d[j][k] = texelFetch(x, base + pix[j][k]);
      } else {
        [[unroll]] for (int ch = 0; ch < 4; ++ch) {
          const int base = item_base + min(c4 * 4 + ch, p.in_c - 1) * plane;
          [[unroll]] for (int j = 0; j < N; ++j)
            [[unroll]] for (int k = 0; k < N; ++k) d[j][k][ch] = texelFetch(x, base + pix[j][k]).r;
        }
      }
      [[unroll]] for (int j = 0; j < N; ++j)
        [[unroll]] for (int k = 0; k < N; ++k) {
          if (!inside[j][k]) d[j][k] = vec4(0.0);
          // Channels past in_c of a planar input (its weights are zero, but its fetch is not).
          if (PACKED_IN == 0 && c4 * 4 + 3 >= p.in_c)
            [[unroll]] for (int ch = 1; ch < 4; ++ch)
              if (c4 * 4 + ch >= p.in_c) d[j][k][ch] = 0.0;
        }
      // V = B^T d B: along y (each column), then along x (each row).
      vec4 v[36];
      [[unroll]] for (int k = 0; k < N; ++k) {
        vec4 l[6];
        [[unroll]] for (int j = 0; j < N; ++j) l[j] = d[j][k];
        input_transform(l);
        [[unroll]] for (int j = 0; j < N; ++j) d[j][k] = l[j];
      }
      [[unroll]] for (int j = 0; j < N; ++j) {
        vec4 l[6];
        [[unroll]] for (int k = 0; k < N; ++k) l[k] = d[j][k];
        input_transform(l);
        [[unroll]] for (int k = 0; k < N; ++k) v[j * N + k] = l[k];
      }
      const int ustep = p.depth_taps * in_texels * p.oc_pad;  // from one point's weights to the next
      vec4 all_w[WEIGHTS_FIRST != 0 ? 36 : 1][OC_BLOCKS];
      if (WEIGHTS_FIRST != 0)
        [[unroll]] for (int q = 0; q < POINTS; ++q)
          [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
            all_w[q][b] = texelFetch(u, urow + c4 * p.oc_pad + q * ustep + b * SUBGROUP);
      [[unroll]] for (int q = 0; q < POINTS; ++q) {
        vec4 w[OC_BLOCKS];
        [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
          w[b] = WEIGHTS_FIRST != 0 ? all_w[q][b] : texelFetch(u, urow + c4 * p.oc_pad + q * ustep + b * SUBGROUP);
        [[unroll]] for (int s = 0; s < SUBGROUP; ++s) {
          const vec4 vs = subgroupShuffle(v[q], s);
          [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b)
            acc[q][s][b] = fma(vs.w, w[b].w, fma(vs.z, w[b].z, fma(vs.y, w[b].y, fma(vs.x, w[b].x, acc[q][s][b]))));
        }
      }
    }
  }

  const int out_plane = p.out_h * p.out_w;
  // A packed F(4x4) output is stored a texel (four channels at one pixel) per lane: lavapipe
  // stores per lane in a loop, each component of a vec4 in the same iteration, so a vec4
  // store costs little more than a float store (bench/README.md), and the
  // residual is fetched a texel at a time too. Lane c of each group of four (channels
  // 4g .. 4g + 3) takes output c of a tile row from the group's lanes.
  const bool texel_stores = PACKED_OUT != 0 && TILE == 4;
  const int group_lane = lane & ~3, column = lane & 3;
  [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) {
  const int oc = ocs[b];
  const bool oc_valid = oc < p.out_c;  // the same for a group of four lanes
  const vec4 scale4 = texelFetch(e, p.e_base + (oc >> 3) * 4 + ((oc >> 2) & 1));
  const vec4 shift4 = texelFetch(e, p.e_base + (oc >> 3) * 4 + 2 + ((oc >> 2) & 1));
  const float scale = scale4[oc & 3], shift = shift4[oc & 3];
  const int out_n = p.out_base + o * p.out_item_stride;
  const int label = p.first_item + o;
  const int map = label == 0 ? 1 : label == p.items - 1 ? 2 : 0;
  const bool reads_residual = p.has_residual != 0;  // else texel 0 of whatever r is bound to
  // In r's texels: RGBA32F when the output is packed, R32F when planar.
  const int res_n = p.res_base + (p.has_residual == 3 ? map * p.res_item_stride : o * p.res_item_stride) /
                                     (PACKED_OUT != 0 ? 4 : 1);
  [[unroll]] for (int s = 0; s < SUBGROUP; ++s) {
    const int ts = t0 + s;
    if (ts >= p.tiles) break;
    const int sr = ts / p.tiles_x, sc = ts - sr * p.tiles_x;
    const int sy = (sr / dilation) * TILE * dilation + sr % dilation;
    const int sx = (sc / dilation) * TILE * dilation + sc % dilation;
    // A^T M A: along y (each column), then along x (each output row).
    float m[6][6];
    [[unroll]] for (int k = 0; k < N; ++k) {
      float l[6];
      [[unroll]] for (int j = 0; j < N; ++j) l[j] = acc[j * N + k][s][b];
      output_transform(l);
      [[unroll]] for (int j = 0; j < TILE; ++j) m[j][k] = l[j];
    }
    [[unroll]] for (int ry = 0; ry < TILE; ++ry) {
      const int oy = sy + ry * dilation;
      if (oy >= p.out_h) break;
      float l[6];
      [[unroll]] for (int k = 0; k < N; ++k) l[k] = m[ry][k];
      output_transform(l);
      if (texel_stores) {
        vec4 t;
        [[unroll]] for (int j = 0; j < 4; ++j) {
          const float c0 = subgroupShuffle(l[0], group_lane + j), c1 = subgroupShuffle(l[1], group_lane + j);
          const float c2 = subgroupShuffle(l[2], group_lane + j), c3 = subgroupShuffle(l[3], group_lane + j);
          t[j] = column == 0 ? c0 : column == 1 ? c1 : column == 2 ? c2 : c3;
        }
        const int ox = sx + column * dilation;
        const int texel = (oc >> 2) * out_plane + oy * p.out_w + ox;
        // One fetch whatever the mode: lavapipe runs both sides of a branch, so a texelFetch
        // under an if is a call for every output anyway.
        const vec4 residual = texelFetch(r, reads_residual ? res_n + texel : 0);
        const vec4 value = finish(t * scale4 + shift4, residual);
        if (oc_valid && ox < p.out_w) y4[(out_n >> 2) + texel] = flush_denormal(value);
      } else {
        [[unroll]] for (int rx = 0; rx < TILE; ++rx) {
          const int ox = sx + rx * dilation;
          if (ox >= p.out_w) break;
          const int pix = oy * p.out_w + ox;
          const int at = PACKED_OUT != 0 ? ((oc >> 2) * out_plane + pix) * 4 + (oc & 3) : oc * out_plane + pix;
          const float residual = texelFetch(r, reads_residual ? res_n + (PACKED_OUT != 0 ? at >> 2 : at) : 0)
                                     [PACKED_OUT != 0 ? oc & 3 : 0];
          const float value = finish(vec4(l[rx] * scale + shift), vec4(residual)).x;
          if (oc_valid) y4[(out_n + at) >> 2][(out_n + at) & 3] = flush_denormal(value);
        }
      }
    }
  }
}
}
