#version 450
#extension GL_EXT_samplerless_texture_functions : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_GOOGLE_include_directive : require
// 3x3 stride-1 2D convolution (any dilation d, any padding), NCHW, by Winograd F(2x2, 3x3), with
// the epilogue fused: y = act(conv(x) * scale + shift) + residual. Same epilogue and bindings as
// conv2d.comp.
//
// Dilation is an address stride: a 2x2 output tile at (x0, y0), (x0+d, y0), (x0, y0+d),
// (x0+d, y0+d) reads the 4x4 input points (x0 - pad + {0,d,2d,3d}, y0 - pad + {0,d,2d,3d}).
// Each invocation holds a strip of TILES such tiles along x, at x0 + 2d * t, so neighbouring
// tiles share two input columns and the strip reads 4 rows of 2 * TILES + 2 columns per input
// channel. Strips cover the map in a d-strided pattern: strip s of a tile row starts at
// x0 = (s / d) * 2 * TILES * d + s % d, tile row r at y0 = (r / d) * 2d + r % d; outputs past
// the map's right / bottom edge are masked. Per input channel the 4x4 input tiles are
// transformed (V = B^T x B, adds only) and multiplied point-wise with the host-transformed
// weights U = G g G^T of 8 output channels: 16 points x 8 channels per tile, against 36 x 8
// multiply-adds of a direct 2x2 tile. The sums are transformed back (A^T M A) at the end.
// Weights are packed as [oc_block][ic][16 points][8 oc] and read as float4 texels; the
// epilogue as [oc_block][scale 8][shift 8]. An invocation computes OC_BLOCKS such blocks, so
// that each input fetch and transform serves 8 * OC_BLOCKS output channels.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int ACTIVATION = 0;  // 0 none, 1 ReLU, 2 LeakyReLU(0.1)
layout(constant_id = 1) const int HAS_RESIDUAL = 0;  // 0 none, 1 after the activation, 2 before it
layout(constant_id = 2) const int DILATION = 1;
layout(constant_id = 3) const int TILES = 4;  // 2x2 tiles per invocation, along x
// Channel layouts: planar NCHW, or packed [n][c / 4][h][w][4 channels] (c a multiple of 4), whose
// input texels (RGBA32F) carry four channels: a gather costs lavapipe about the same for a float4
// as for a float, so packing cuts the input gathers 4x, and each accumulator is loaded and
// stored once per four channels, so packed convs run faster (bench/README.md). The
// residual has the output's layout.
layout(constant_id = 4) const int PACKED_IN = 0;
layout(constant_id = 5) const int PACKED_OUT = 0;
layout(constant_id = 6) const int OC_BLOCKS = 1;    // blocks of 8 output channels per invocation

// Texels of one input channel's weights in a block: 16 points x 2 halves.
const int W_CHANNEL_TEXELS = 32;
#include "winograd_interface.glsl"

#include "conv2d_params.glsl"

// Index of (channel, y, x) of one item of the output (and residual) in its layout.
int out_index(int oc, int oy, int ox) {
  int pix = oy * p.out_w + ox;
  return PACKED_OUT != 0 ? ((oc >> 2) * p.out_h * p.out_w + pix) * 4 + (oc & 3) : oc * p.out_h * p.out_w + pix;
}

#include "activation.glsl"
#include "flush_denormal.glsl"

// Where winograd_store.glsl puts point (ry, rx) of tile t.
#define WINOGRAD_OY(ry) (y0 + (ry) * DILATION)
#define WINOGRAD_OX(t, rx) (x0 + (2 * (t) + (rx)) * DILATION)
#define WINOGRAD_OUT_H p.out_h
#define WINOGRAD_OUT_W p.out_w

void main() {
  const int inv = int(gl_GlobalInvocationID.x);
  const int ty = inv / p.strips_x;
  const int s = inv - ty * p.strips_x;
  const int y0 = (ty / DILATION) * 2 * DILATION + ty % DILATION;
  const int x0 = (s / DILATION) * 2 * TILES * DILATION + s % DILATION;
  const int n = int(gl_GlobalInvocationID.z) / p.oc_groups;
  const int ocb = (int(gl_GlobalInvocationID.z) - n * p.oc_groups) * OC_BLOCKS;  // first block
  if (y0 >= p.out_h || x0 >= p.out_w) return;

  // Clamp every fetch into the image so it stays in bounds on any device, and zero the padding.
  int col[COLS];
  bool col_in[COLS];
  [[unroll]] for (int k = 0; k < COLS; ++k) {
    int ix = x0 - p.pad + k * DILATION;
    col_in[k] = ix >= 0 && ix < p.in_w;
    col[k] = clamp(ix, 0, p.in_w - 1);
  }
  int row[4];
  bool row_in[4];
  [[unroll]] for (int j = 0; j < 4; ++j) {
    int iy = y0 - p.pad + j * DILATION;
    row_in[j] = iy >= 0 && iy < p.in_h;
    row[j] = clamp(iy, 0, p.in_h - 1) * p.in_w;
  }

  vec4 acc[TILES][16][OC_VECS];
  [[unroll]] for (int t = 0; t < TILES; ++t)
    [[unroll]] for (int q = 0; q < 16; ++q)
      [[unroll]] for (int h = 0; h < OC_VECS; ++h) acc[t][q][h] = vec4(0.0);

  const int plane = p.in_h * p.in_w;
  int in_plane = p.in_base + n * p.in_batch_stride;
  // The weights of block ocb + b start at texel wbase[b] (see winograd_accumulate.glsl).
  int wbase[OC_BLOCKS];
  [[unroll]] for (int b = 0; b < OC_BLOCKS; ++b) wbase[b] = p.w_base + (ocb + b) * p.in_c * W_CHANNEL_TEXELS;
  for (int g = 0; g < p.in_c; g += IC_PER_TEXEL, in_plane += plane) {
    #include "winograd_accumulate.glsl"
  }

  #include "winograd_scale_shift.glsl"
  const int out_n = p.out_base + n * p.out_batch_stride;
  const int res_n = p.res_base + n * p.res_batch_stride;
  #include "winograd_store.glsl"
}
