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

BoundSpan unused_texels(const vk::Device& device, const DeviceSpan& span) {
  return bind_texels(device, span.sub(0, 1), VK_FORMAT_R32_SFLOAT);
}

}  // namespace vkdps::ops
