// What every op's host side needs: the device, the pipeline cache and the
// recorder it appends to, plus a way to bind a span of a buffer that keeps to
// the device's offset alignment and binding-size limits.
#pragma once

#include <vulkan/vulkan.h>

#include <cstddef>
#include <cstdint>

#include "vk/command_recorder.hpp"
#include "vk/device.hpp"
#include "vk/pipeline.hpp"

namespace vkdps::ops {

// `count` float32 elements starting `offset` bytes into `buffer` (offset a multiple of 4).
struct DeviceSpan {
  VkBuffer buffer = VK_NULL_HANDLE;
  VkDeviceSize offset = 0;
  size_t count = 0;

  DeviceSpan sub(size_t first, size_t n) const { return {buffer, offset + first * 4, n}; }
};

// Multiply-adds of the convs recorded, counted by the conv recorders when an
// OpContext points to one: those of direct convolution (the GFLOP/s convention of
// vkdps-bench) and those the kernel chosen performs (Winograd F(2x2, 3x3): 16 per
// 2x2 output tile and input channel instead of 36), so that a rate can be set
// against the device's arithmetic ceiling for the algorithm that ran.
struct ConvWork {
  double direct_macs = 0;
  double algorithm_macs = 0;
};

// How an op's activations are laid out: Planar [n][c][h][w], or Packed4
// [n][c / 4][h][w][4 channels] (c a multiple of 4), which the conv kernels read four channels
// per float4 texel (4x fewer input gathers, and one accumulator update per four channels, so
// packed convs run faster: bench/README.md). Both hold the same number of floats;
// shaders/channel_layout.glsl indexes both.
enum class ChannelLayout : uint32_t { Planar = 0, Packed4 = 1 };

// Throws InvalidArgument naming `op` where a Packed4 `layout` has a channel count that is no
// multiple of 4.
void check_packed_channels(ChannelLayout layout, int channels, const char* op);

struct OpContext {
  const vk::Device& device;
  vk::PipelineCache& pipelines;
  vk::CommandRecorder& recorder;
  ConvWork* work = nullptr;
};

// A binding plus the element index, inside the bound range, where the span starts:
// the binding's offset is rounded down to minStorageBufferOffsetAlignment and the
// remainder is handed to the shader as a base index.
struct BoundSpan {
  vk::BufferBinding binding;
  uint32_t base = 0;
};

BoundSpan bind_span(const vk::Device& device, const DeviceSpan& span, bool written);

// bind_span for an output the shader of `op` writes, a float4 at a time where `float4_stores`
// (`vec4 y4[]`, for packed layouts: lavapipe stores a vec4 in one per-lane loop): its base
// must then be a whole float4 of the binding, else InvalidArgument naming `op`.
BoundSpan bind_output(const vk::Device& device, const DeviceSpan& span, bool float4_stores, const char* op);

// bind_span for a shader's float4 array (`vec4 x[]`): the span must start on a whole float4 of
// the binding, else InvalidArgument naming `op`; `base` then counts float4s.
BoundSpan bind_float4s(const vk::Device& device, const DeviceSpan& span, bool written, const char* op);

// The same for a read-only uniform texel buffer of `format` (VK_FORMAT_R32_SFLOAT,
// or VK_FORMAT_R32G32B32A32_SFLOAT for float4 texels): the offset is rounded down
// to minTexelBufferOffsetAlignment and `base` counts texels. A float4 view needs
// the span to start and end on whole float4s.
BoundSpan bind_texels(const vk::Device& device, const DeviceSpan& span, VkFormat format);

// A texel binding the shader does not read this time (an absent residual): the first texel
// of `span` in `format`, the format the binding has when it is read, so that the pipeline
// keeps one lavapipe variant (vk/buffer.hpp says why).
BoundSpan unused_texels(const vk::Device& device, const DeviceSpan& span, VkFormat format);

// Largest number of float elements one binding may cover, keeping room for the
// alignment remainder.
size_t max_binding_elements(const vk::Device& device);
// The same for an R32_SFLOAT uniform texel buffer (maxTexelBufferElements).
size_t max_texel_binding_elements(const vk::Device& device);

inline uint32_t div_up(size_t value, size_t divisor) { return static_cast<uint32_t>((value + divisor - 1) / divisor); }

}  // namespace vkdps::ops
