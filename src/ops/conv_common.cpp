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

ConvBindingLimits conv_binding_limits(const vk::Device& device) {
  return {max_binding_elements(device), max_texel_binding_elements(device)};
}

int conv_output_size(int input, int kernel, int stride, int dilation, int padding) {
  return (input + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
}

}  // namespace vkdps::ops
