// Pieces shared by conv2d and conv3d: the activation enum, the fused
// epilogue, and the host-side weight packing both shaders read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "ops/op_context.hpp"

namespace vkdps::ops {

enum class Activation : uint32_t { None = 0, ReLU = 1, LeakyReLU = 2 };  // LeakyReLU slope 0.1

// Output channels are packed in blocks of this many (see conv_tiling for how
// the shaders split them over invocations).
constexpr int kOutChannelBlock = 8;

// Weights in the shaders' layout: [oc_block][ic][taps...][8 oc], zero-padded
// past out_channels, and the epilogue [oc_block][scale 8][shift 8], where the
// conv's optional bias has been folded into the shift: y = conv * scale + shift.
// The shaders read both as float4 texels, so each device copy must start at a
// multiple of conv_weights_alignment_bytes().
struct PackedConv {
  std::vector<float> weights;
  std::vector<float> epilogue;
  int oc_blocks = 0;
};

// `weights` is PyTorch's [out][in][taps] layout with `taps` = kh*kw or kd*kh*kw.
// `bias`, `scale`, `shift` are per output channel and may be null.
PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights,
                     const float* bias, const float* scale, const float* shift);

// Device copies of a PackedConv.
struct ConvWeights {
  DeviceSpan weights;
  DeviceSpan epilogue;
};

// Byte alignment the device copies of PackedConv::weights and ::epilogue need:
// they are bound as float4 uniform texel buffers (and may be bound as storage buffers).
size_t conv_weights_alignment_bytes(const vk::Device& device);

// How the conv shaders split the output channels over invocations: each computes
// 4 * oc_vecs channels (8, or 4 for convs of at most 4 channels, which would
// otherwise waste most of an 8-channel tile), in oc_blocks blocks.
struct ConvTiling {
  int oc_vecs = 2;
  int oc_blocks = 0;
};
ConvTiling conv_tiling(int out_channels);

int conv_output_size(int input, int kernel, int stride, int dilation, int padding);

}  // namespace vkdps::ops
