#include "ops/op_context.hpp"

#include <string>

#include "vkdps/error.hpp"

namespace vkdps::ops {

size_t max_binding_elements(const vk::Device& device) {
  const auto& limits = device.limits();
  return (limits.maxStorageBufferRange - limits.minStorageBufferOffsetAlignment) / 4;
}

size_t max_texel_binding_elements(const vk::Device& device) {
  const auto& limits = device.limits();
  return limits.maxTexelBufferElements - limits.minTexelBufferOffsetAlignment / 4;
}

void check_packed_channels(ChannelLayout layout, int channels, const char* op) {
  if (layout == ChannelLayout::Packed4 && channels % 4 != 0)
    throw Error(ErrorCode::InvalidArgument,
                std::string(op) + ": a packed layout needs a multiple of 4 channels, got " + std::to_string(channels));
}

BoundSpan bind_span(const vk::Device& device, const DeviceSpan& span, bool written) {
  if (span.buffer == VK_NULL_HANDLE || span.count == 0)
    throw Error(ErrorCode::InvalidArgument, "an op was given an empty buffer span");
  if (span.offset % 4 != 0) throw Error(ErrorCode::InvalidArgument, "a buffer span is not aligned to 4 bytes");
  const VkDeviceSize alignment = device.limits().minStorageBufferOffsetAlignment;
  VkDeviceSize aligned = span.offset / alignment * alignment;
  VkDeviceSize range = span.offset - aligned + span.count * 4;
  if (range > device.limits().maxStorageBufferRange)
    throw Error(ErrorCode::LimitExceeded,
                "a binding of " + std::to_string(range) + " bytes exceeds maxStorageBufferRange (" +
                    std::to_string(device.limits().maxStorageBufferRange) + "); the op must be chunked");
  BoundSpan bound;
  bound.binding = {span.buffer, aligned, range, written};
  bound.base = static_cast<uint32_t>((span.offset - aligned) / 4);
  return bound;
}

BoundSpan bind_output(const vk::Device& device, const DeviceSpan& span, bool float4_stores, const char* op) {
  BoundSpan bound = bind_span(device, span, true);
  if (float4_stores && bound.base % 4 != 0)
    throw Error(ErrorCode::InvalidArgument, std::string(op) + ": a packed output must start at a whole texel");
  return bound;
}

BoundSpan bind_float4s(const vk::Device& device, const DeviceSpan& span, bool written, const char* op) {
  BoundSpan bound = bind_span(device, span, written);
  if (bound.base % 4 != 0)
    throw Error(ErrorCode::InvalidArgument, std::string(op) + ": a float4 array must start on a 16-byte boundary");
  bound.base /= 4;
  return bound;
}

BoundSpan bind_texels(const vk::Device& device, const DeviceSpan& span, VkFormat format) {
  if (span.buffer == VK_NULL_HANDLE || span.count == 0)
    throw Error(ErrorCode::InvalidArgument, "an op was given an empty buffer span");
  const VkDeviceSize texel = format == VK_FORMAT_R32G32B32A32_SFLOAT ? 16 : 4;
  if (span.offset % texel != 0 || span.count * 4 % texel != 0)
    throw Error(ErrorCode::InvalidArgument, "a texel-buffer span is not a whole number of texels");
  const VkDeviceSize alignment = device.limits().minTexelBufferOffsetAlignment;
  VkDeviceSize aligned = span.offset / alignment * alignment;
  VkDeviceSize range = span.offset - aligned + span.count * 4;
  if (range / texel > device.limits().maxTexelBufferElements)
    throw Error(ErrorCode::LimitExceeded, "a texel-buffer binding of " + std::to_string(range / texel) +
                                              " texels exceeds maxTexelBufferElements (" +
                                              std::to_string(device.limits().maxTexelBufferElements) +
                                              "); the op must be chunked");
  BoundSpan bound;
  bound.binding = {span.buffer, aligned, range, false, format};
  bound.base = static_cast<uint32_t>((span.offset - aligned) / texel);
  return bound;
}

BoundSpan unused_texels(const vk::Device& device, const DeviceSpan& span, VkFormat format) {
  return bind_texels(device, span.sub(0, format == VK_FORMAT_R32G32B32A32_SFLOAT ? 4 : 1), format);
}

}  // namespace vkdps::ops
