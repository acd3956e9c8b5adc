// Pieces shared by conv2d and conv3d: the fused epilogue and the host-side weight packing both shaders read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "ops/activation.hpp"
#include "ops/op_context.hpp"

namespace vkdps::ops {

// Output channels are packed in blocks of this many (see conv_tiling for how
// the shaders split them over invocations).
constexpr int kOutChannelBlock = 8;

// Weights in the shaders' layout: [oc_block][ic][taps...][8 oc], zero-padded
// past out_channels, and the epilogue [oc_block][scale 8][shift 8], where the
// conv's optional bias has been folded into the shift: y = conv * scale + shift.
// The shaders read both as float4 texels, so each device copy must start at a
// multiple of conv_weights_alignment_bytes().
//
// Which kernel a conv runs with, and so how its weights are packed:
// - Direct: the direct-convolution shaders, weights [oc_block][ic][taps][8 oc].
// - Winograd2x2: Winograd F(2x2, 3x3) shaders (3x3 stride-1 convs, any dilation, and
//   3x3x3 convs with Winograd over h, w and a direct sum over the 3 depth taps). The
//   weights are transformed on the host, U = G g G^T per (oc, ic[, kd]), and packed as
//   [oc_block][ic][kd (3D only)][16 Winograd points, row-major 4x4][8 oc].
// - WinogradOcLanes: the same transform in a kernel whose lanes are output channels
//   (ops/winograd_oc_lanes.hpp, for CPU devices); the weights are packed as
//   [16 points][kd (3D only)][ic / 4][oc, padded to 32][4 ic], zero-padded.
// - WinogradOcLanes4x4: Winograd F(4x4, 3x3) in that kernel, U = G g G^T with Lavin and
//   Gray's 6x3 G, packed as WinogradOcLanes with 36 points.
// The epilogue layout is the same for all.
enum class ConvLayout : uint32_t { Direct = 0, Winograd2x2 = 1, WinogradOcLanes = 2, WinogradOcLanes4x4 = 3 };

// Winograd tile side (outputs per tile along y and x) of a layout: 2, 4, or 0 (direct).
int winograd_tile(ConvLayout layout);

// The layouts of the kernel with lanes over output channels (ops/winograd_oc_lanes.hpp).
bool is_oc_lanes_layout(ConvLayout layout);

// Host copy of `items` x channels x plane floats from Planar to Packed4 (channels a multiple of 4).
std::vector<float> pack_channels4(const std::vector<float>& planar, int items, int channels, size_t plane);

struct PackedConv {
  std::vector<float> weights;
  std::vector<float> epilogue;
  int oc_blocks = 0;
  ConvLayout layout = ConvLayout::Direct;
};

// `weights` is PyTorch's [out][in][taps] layout with `taps` = kh*kw or kd*kh*kw.
// `bias`, `scale`, `shift` are per output channel and may be null.
// Packed in `layout`; Winograd2x2 needs taps = 9 (3x3) or 27 (3x3x3).
PackedConv pack_conv(int in_channels, int out_channels, int taps, const float* weights, const float* bias,
                     const float* scale, const float* shift, ConvLayout layout);

// A conv kernel: its algorithm, which fixes how its weights are packed, and its variant
// (ops/conv_kernels.hpp lists which kernels each conv may run with on each device).
struct ConvKernel {
  ConvLayout layout = ConvLayout::Direct;
  // oc-lanes layouts: each step of 4 input channels fetches the weights of all its Winograd
  // points before its multiply-adds (winograd_oc_lanes.comp's WEIGHTS_FIRST).
  bool weights_first = false;

  constexpr ConvKernel() = default;
  // A layout's kernel (implicit: where only the layout matters, a layout is the kernel).
  constexpr ConvKernel(ConvLayout kernel_layout,
                       bool fetch_weights_first = false)  // NOLINT(google-explicit-constructor)
      : layout(kernel_layout), weights_first(fetch_weights_first) {}
  bool operator==(const ConvKernel&) const = default;
};

// Device copies of a PackedConv, and the kernel record_conv2d / record_conv3d run them with;
// its layout must be the PackedConv's.
struct ConvWeights {
  DeviceSpan weights;
  DeviceSpan epilogue;
  ConvKernel kernel;
};

// Number of floats of PackedConv::weights for a layout (the recorders check it).
size_t packed_weights_count(int in_channels, int out_channels, int taps, ConvLayout layout);
// The same for PackedConv::epilogue (any layout).
size_t packed_epilogue_count(int out_channels);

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

// The binding limits a conv's dispatches keep to, in floats: its output is a storage buffer,
// its input and residual are uniform texel buffers (of float4 texels for a packed input).
struct ConvBindingLimits {
  size_t storage = 0;
  size_t texel = 0;
  size_t input(bool packed_in) const { return packed_in ? 4 * texel : texel; }
};

ConvBindingLimits conv_binding_limits(const vk::Device& device);

// Floats from the start of the first of `items` items, `stride` apart, to the end of the
// last, each `item` floats long.
inline size_t items_span(size_t items, size_t stride, size_t item) { return (items - 1) * stride + item; }

// Items per dispatch for a conv whose bindings may not hold all its items: `items`, halved
// (rounding up) while more than one and `fits(n)` says n items overflow a binding.
template <typename Fits>
int halve_until_fits(int items, Fits fits) {
  while (items > 1 && !fits(items)) items = (items + 1) / 2;
  return items;
}

// A host size or offset as the 32-bit int of a conv shader's push constants.
inline int32_t push_int(size_t value) { return static_cast<int32_t>(value); }

// Adds a conv of `direct_macs` direct multiply-adds to ctx.work (when set), with the
// multiply-adds its kernel performs: Winograd F(2x2, 3x3) does 16 per 2x2 tile where direct
// convolution does 36, F(4x4, 3x3) 36 per 4x4 tile against 144 (3x3x3 convs: Winograd over
// h and w, direct over the depth taps).
void count_conv_work(OpContext& ctx, double direct_macs, ConvLayout layout);

}  // namespace vkdps::ops
