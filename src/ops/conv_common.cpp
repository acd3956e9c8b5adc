#include "ops/conv_common.hpp"

#include <algorithm>
#include <string>

#include "ops/winograd_oc_lanes.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// Winograd F(2x2, 3x3) or F(4x4, 3x3) weight transform of one 3x3 kernel g[ky][kx]:
// U = G g G^T in float64, rounded once to float32; U[i][j] (n x n, n = tile + 2) with i along
// y, j along x.
void winograd_transform(int tile, const float* g, float* u) {
  static const double G2[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
  static const double G4[6][3] = {{1.0 / 4, 0, 0},
                                  {-1.0 / 6, -1.0 / 6, -1.0 / 6},
                                  {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                                  {1.0 / 24, 1.0 / 12, 1.0 / 6},
                                  {1.0 / 24, -1.0 / 12, 1.0 / 6},
                                  {0, 0, 1}};
  const int n = tile + 2;
  auto G = [&](int i, int k) { return tile == 2 ? G2[i][k] : G4[i][k]; };
  double gt[6][3];  // G g
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) {
      double sum = 0;
      for (int m = 0; m < 3; ++m) sum += G(i, m) * g[m * 3 + k];
      gt[i][k] = sum;
    }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      double sum = 0;
      for (int k = 0; k < 3; ++k) sum += gt[i][k] * G(j, k);
      u[i * n + j] = static_cast<float>(sum);
    }
}

}  // namespace

std::vector<float> pack_channels4(const std::vector<float>& planar, int items, int channels, size_t plane) {
  if (channels % 4 != 0 || planar.size() != static_cast<size_t>(items) * channels * plane)
    throw Error(ErrorCode::InvalidArgument, "pack_channels4: the size is not items x channels x plane");
  std::vector<float> packed(planar.size());
  for (size_t item = 0; item < static_cast<size_t>(items); ++item)
    for (int c = 0; c < channels; ++c)
      for (size_t i = 0; i < plane; ++i)
        packed[((item * channels / 4 + c / 4) * plane + i) * 4 + c % 4] = planar[(item * channels + c) * plane + i];
  return packed;
}

int winograd_tile(ConvLayout layout) {
  switch (layout) {
    case ConvLayout::Winograd2x2:
    case ConvLayout::WinogradOcLanes:
      return 2;
    case ConvLayout::WinogradOcLanes4x4:
      return 4;
    case ConvLayout::Direct:
      break;
  }
  return 0;
}

bool is_oc_lanes_layout(ConvLayout layout) {
  return layout == ConvLayout::WinogradOcLanes || layout == ConvLayout::WinogradOcLanes4x4;
}

size_t packed_weights_count(int in_channels, int out_channels, int taps, ConvLayout layout) {
  if (is_oc_lanes_layout(layout))
    return static_cast<size_t>((winograd_tile(layout) + 2) * (winograd_tile(layout) + 2)) * (taps / 9) *
           ((in_channels + 3) / 4) * winograd_oc_lanes_padded_channels(out_channels) * 4;
  const size_t padded =
      static_cast<size_t>((out_channels + kOutChannelBlock - 1) / kOutChannelBlock) * kOutChannelBlock;
  const size_t packed_taps = layout == ConvLayout::Winograd2x2 ? static_cast<size_t>(taps / 9) * 16 : taps;
  return padded * in_channels * packed_taps;
}

// Winograd F(2x2, 3x3) runs 2.25x fewer multiply-adds than direct convolution, at the cost of
// transforms and of 16 weight float4 pairs per input channel (against 9). It is used for 3x3
// stride-1 convs (any dilation) with more than 4 output channels. Convs of at most 4 output
// channels (context6 32 -> 1) stay direct: the direct kernel's 4-channel tile wastes no
// lanes, while the Winograd kernel's 8-channel block would compute mostly padding. 1x1 and
// stride-2 convs have no Winograd form here. DPSNet's smallest 3x3 stride-1 map is 60 x 80 at
// 1/4 scale, large enough for the Winograd kernel's strips (see conv2d.cpp for how it covers
// dilated maps). Dilation 8 (context3 128 -> 96) was direct while strips held at most 4 tiles
// (10 outputs per residue class of an 80-pixel row fit 8-output strips badly); with 5-tile
// strips it is Winograd too, and faster than the direct kernel on lavapipe (bench/README.md).
//
// CPU devices take F(4x4, 3x3) in the oc-lanes kernel (WinogradOcLanes4x4): 4x fewer
// multiply-adds than direct convolution, and faster than F(2x2) in the same kernel on every
// DPSNet conv, in 0.61-0.93x its time at 512-bit lanes (bench/README.md, "Issue 22, F(4x4) as
// the CPU default"). Each of its pipelines costs lavapipe about 1 s to create in every
// process; F(2x2) stays a measured variant (vkdps-bench --variants), tested with the others.
//
// On CPU devices, convs whose input channels are no multiple of 4 (DPSNet's context layer 0's
// per-label part, 1 channel) run direct: they cannot take the packed input the network's other
// convs read, and a planar input in the oc-lanes kernel is a pipeline of its own, about 1 s of
// lavapipe's time in every process for a conv that does 1/33 of that layer's work.
ConvLayout conv2d_layout(int in_channels, int out_channels, int kernel, int stride, int dilation, ConvTarget target) {
  (void)dilation;
  if (kernel != 3 || stride != 1 || out_channels <= 4) return ConvLayout::Direct;
  if (target == ConvTarget::CpuLanes) return in_channels % 4 == 0 ? ConvLayout::WinogradOcLanes4x4 : ConvLayout::Direct;
  return ConvLayout::Winograd2x2;
}

ConvTarget conv_target(const vk::Device& device) {
  return device.info().type == "cpu" && winograd_oc_lanes_supported(device) ? ConvTarget::CpuLanes : ConvTarget::Gpu;
}

// 3x3x3: Winograd over h and w, direct over the 3 depth taps (2.25x fewer multiply-adds, and
// faster than direct on dres0 and dres at 60 x 80: bench/README.md); as for conv2d,
// convs of at most 4 output channels (classify's 32 -> 1) stay direct; CPU devices take the
// oc-lanes kernel with F(4x4) over h and w, for the reason conv2d_layout gives.
ConvLayout conv3d_layout(int in_channels, int out_channels, ConvTarget target) {
  (void)in_channels;
  if (out_channels <= 4) return ConvLayout::Direct;
  return target == ConvTarget::CpuLanes ? ConvLayout::WinogradOcLanes4x4 : ConvLayout::Winograd2x2;
}

// A strip of T tiles covers 2T outputs of one residue class of x mod d; a class of n outputs
// takes ceil(n / 2T) strips, so wide dilations waste part of the last strip (d = 16 on an
// 80-pixel row: 5 outputs per class). A strip costs about 2 + T tiles' time (its weight fetches
// are shared by its tiles). On lavapipe at 60 x 80, 5-tile strips beat 4-tile ones where both
// fit the rows exactly, 1-tile strips were far slower per tile, and T = 6, 7 or 8 were slower
// than 5, their accumulators overflowing what LLVM keeps close (bench/README.md). Take the T
// with the least strips * (2 + T), the larger on ties. 80-wide rows: T = 5 at d = 1, 2, 4, 8;
// T = 3 at d = 16.
int winograd_strip_tiles(int out_w, int dilation) {
  const int per_class = (out_w + dilation - 1) / dilation;
  int best = 0, best_cost = 0;
  for (int t = 5; t >= 2; --t) {
    const int cost = (per_class + 2 * t - 1) / (2 * t) * (2 + t);
    if (best == 0 || cost < best_cost) best = t, best_cost = cost;
  }
  return best;
}

size_t packed_epilogue_count(int out_channels) {
  return static_cast<size_t>((out_channels + kOutChannelBlock - 1) / kOutChannelBlock) * kOutChannelBlock * 2;
}

PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights, const float* bias,
                     const float* scale, const float* shift, ConvLayout layout) {
  const int tile = winograd_tile(layout);
  const bool winograd = tile != 0;
  const bool oc_lanes = is_oc_lanes_layout(layout);
  if (winograd && taps != 9 && taps != 27)
    throw Error(ErrorCode::InvalidArgument,
                "Winograd weights need a 3x3 or 3x3x3 kernel, got " + std::to_string(taps) + " taps");
  PackedConv packed;
  packed.layout = layout;
  packed.oc_blocks = (out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  // Per (oc, ic): `taps` weights (Direct) or taps / 9 transformed kernels of n x n points
  // (Winograd, n = tile + 2).
  const int depth_taps = taps / 9;
  const int points = (tile + 2) * (tile + 2);
  const int out_taps = winograd ? depth_taps * points : taps;
  packed.weights.assign(packed_weights_count(in_channels, out_channels, taps, layout), 0.0f);
  const size_t in_texels = (in_channels + 3) / 4, oc_pad = winograd_oc_lanes_padded_channels(out_channels);
  std::vector<float> kernel(out_taps);
  for (int oc = 0; oc < out_channels; ++oc) {
    const int block = oc / kOutChannelBlock, lane = oc % kOutChannelBlock;
    for (int ic = 0; ic < in_channels; ++ic) {
      const float* src = weights + (static_cast<size_t>(oc) * in_channels + ic) * taps;
      if (winograd)
        for (int kd = 0; kd < depth_taps; ++kd) winograd_transform(tile, src + kd * 9, kernel.data() + kd * points);
      else
        std::copy(src, src + taps, kernel.begin());
      for (int t = 0; t < out_taps; ++t) {
        size_t dst = ((static_cast<size_t>(block) * in_channels + ic) * out_taps + t) * kOutChannelBlock + lane;
        if (oc_lanes) {
          // Point q of depth tap kd: [q][kd][ic / 4][oc][ic % 4].
          const size_t q = t % points, kd = t / points;
          dst = (((q * depth_taps + kd) * in_texels + ic / 4) * oc_pad + oc) * 4 + ic % 4;
        }
        packed.weights[dst] = kernel[t];
      }
    }
  }
  packed.epilogue.assign(packed_epilogue_count(out_channels), 0.0f);
  for (int oc = 0; oc < out_channels; ++oc) {
    const int block = oc / kOutChannelBlock, lane = oc % kOutChannelBlock;
    float s = scale ? scale[oc] : 1.0f;
    float b = bias ? bias[oc] : 0.0f;
    float t = shift ? shift[oc] : 0.0f;
    packed.epilogue[block * 2 * kOutChannelBlock + lane] = s;
    packed.epilogue[block * 2 * kOutChannelBlock + kOutChannelBlock + lane] = b * s + t;
  }
  return packed;
}

size_t conv_weights_alignment_bytes(const vk::Device& device) {
  const auto& limits = device.limits();
  return std::max<size_t>({16, limits.minTexelBufferOffsetAlignment, limits.minStorageBufferOffsetAlignment});
}

int winograd_blocks_per_invocation(int in_channels, int oc_blocks) {
  return in_channels >= 96 && oc_blocks % 2 == 0 ? 2 : 1;
}

ConvTiling conv_tiling(int out_channels) {
  ConvTiling tiling;
  tiling.oc_vecs = out_channels <= 4 ? 1 : 2;
  tiling.oc_blocks = (out_channels + 4 * tiling.oc_vecs - 1) / (4 * tiling.oc_vecs);
  return tiling;
}

void count_conv_work(OpContext& ctx, double direct_macs, ConvLayout layout) {
  if (!ctx.work) return;
  ctx.work->direct_macs += direct_macs;
  const int tile = winograd_tile(layout);
  // Per tile: (tile + 2)^2 multiply-adds against 9 tile^2.
  ctx.work->algorithm_macs += tile == 0 ? direct_macs : direct_macs * (tile + 2) * (tile + 2) / (9.0 * tile * tile);
}

int conv_output_size(int input, int kernel, int stride, int dilation, int padding) {
  return (input + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
}

}  // namespace vkdps::ops
