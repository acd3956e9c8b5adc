#include "ops/conv_common.hpp"

#include <algorithm>
#include <string>

#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// Winograd F(2x2, 3x3) weight transform of one 3x3 kernel g[ky][kx]: U = G g G^T in
// float64, rounded once to float32; U[i][j] with i along y, j along x.
void winograd_transform(const float* g, float* u) {
  static const double G[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
  double gt[4][3];  // G g
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 3; ++k) {
      double sum = 0;
      for (int m = 0; m < 3; ++m) sum += G[i][m] * g[m * 3 + k];
      gt[i][k] = sum;
    }
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      double sum = 0;
      for (int k = 0; k < 3; ++k) sum += gt[i][k] * G[j][k];
      u[i * 4 + j] = static_cast<float>(sum);
    }
}

}  // namespace

size_t packed_weights_count(int in_channels, int out_channels, int taps, ConvLayout layout) {
  const size_t padded = static_cast<size_t>((out_channels + kOutChannelBlock - 1) / kOutChannelBlock) * kOutChannelBlock;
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
// dilated maps). Measured on lavapipe, 2 threads, DPSNet's 60 x 80 maps, direct and Winograd
// interleaved in one submission: Winograd ran 1.15-1.45x faster at dilations 1, 2, 4 and 16, but
// 0.8-1.0x at dilation 8 (context3 128 -> 96: 10 outputs per residue class of an 80-pixel row,
// a poor fit for the 4-8-output strips), so dilation 8 stays direct.
ConvLayout conv2d_layout(int in_channels, int out_channels, int kernel, int stride, int dilation) {
  (void)in_channels;
  if (kernel == 3 && stride == 1 && out_channels > 4 && dilation != 8) return ConvLayout::Winograd2x2;
  return ConvLayout::Direct;
}

// 3x3x3: Winograd over h and w, direct over the 3 depth taps (2.25x fewer multiply-adds;
// measured 1.15-1.27x faster on dres0 64 -> 32 and dres 32 -> 32 at 60 x 80); as for conv2d,
// convs of at most 4 output channels (classify's 32 -> 1) stay direct.
ConvLayout conv3d_layout(int in_channels, int out_channels) {
  (void)in_channels;
  return out_channels > 4 ? ConvLayout::Winograd2x2 : ConvLayout::Direct;
}

PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights,
                     const float* bias, const float* scale, const float* shift) {
  return pack_conv(in_channels, out_channels, taps, weights, bias, scale, shift, ConvLayout::Direct);
}

PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights,
                     const float* bias, const float* scale, const float* shift, ConvLayout layout) {
  if (layout == ConvLayout::Winograd2x2 && taps != 9 && taps != 27)
    throw Error(ErrorCode::InvalidArgument,
                "Winograd weights need a 3x3 or 3x3x3 kernel, got " + std::to_string(taps) + " taps");
  PackedConv packed;
  packed.layout = layout;
  packed.oc_blocks = (out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int padded = packed.oc_blocks * kOutChannelBlock;
  // Per (oc, ic): `taps` weights (Direct) or taps / 9 transformed 4x4 kernels (Winograd).
  const int out_taps = layout == ConvLayout::Winograd2x2 ? taps / 9 * 16 : taps;
  packed.weights.assign(static_cast<size_t>(padded) * in_channels * out_taps, 0.0f);
  std::vector<float> kernel(out_taps);
  for (int oc = 0; oc < out_channels; ++oc) {
    const int block = oc / kOutChannelBlock, lane = oc % kOutChannelBlock;
    for (int ic = 0; ic < in_channels; ++ic) {
      const float* src = weights + (static_cast<size_t>(oc) * in_channels + ic) * taps;
      if (layout == ConvLayout::Winograd2x2)
        for (int kd = 0; kd < taps / 9; ++kd) winograd_transform(src + kd * 9, kernel.data() + kd * 16);
      else
        std::copy(src, src + taps, kernel.begin());
      for (int t = 0; t < out_taps; ++t) {
        size_t dst = ((static_cast<size_t>(block) * in_channels + ic) * out_taps + t) * kOutChannelBlock + lane;
        packed.weights[dst] = kernel[t];
      }
    }
  }
  packed.epilogue.assign(static_cast<size_t>(padded) * 2, 0.0f);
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

int conv_output_size(int input, int kernel, int stride, int dilation, int padding) {
  return (input + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
}

}  // namespace vkdps::ops
