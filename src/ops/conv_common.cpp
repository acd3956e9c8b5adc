#include "ops/conv_common.hpp"

#include <algorithm>

namespace vkdps::ops {

PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights,
                     const float* bias, const float* scale, const float* shift) {
  PackedConv packed;
  packed.oc_blocks = (out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int padded = packed.oc_blocks * kOutChannelBlock;
  packed.weights.assign(static_cast<size_t>(padded) * in_channels * taps, 0.0f);
  for (int oc = 0; oc < out_channels; ++oc) {
    const int block = oc / kOutChannelBlock, lane = oc % kOutChannelBlock;
    for (int ic = 0; ic < in_channels; ++ic)
      for (int t = 0; t < taps; ++t) {
        size_t src = (static_cast<size_t>(oc) * in_channels + ic) * taps + t;
        size_t dst = ((static_cast<size_t>(block) * in_channels + ic) * taps + t) * kOutChannelBlock + lane;
        packed.weights[dst] = weights[src];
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
