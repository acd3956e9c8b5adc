#include "ops/op_context.hpp"

#include <string>

#include "vkdps/error.hpp"

namespace vkdps::ops {

size_t max_binding_elements(const vk::Device& device) {
  const auto& limits = device.limits();
  return (limits.maxStorageBufferRange - limits.minStorageBufferOffsetAlignment) / 4;
}

BoundSpan bind_span(const vk::Device& device, const DeviceSpan& span, bool written) {
  if (span.buffer == VK_NULL_HANDLE || span.count == 0)
    throw Error(ErrorCode::InvalidArgument, "an op was given an empty buffer span");
  if (span.offset % 4 != 0)
    throw Error(ErrorCode::InvalidArgument, "a buffer span is not aligned to 4 bytes");
  const VkDeviceSize alignment = device.limits().minStorageBufferOffsetAlignment;
  VkDeviceSize aligned = span.offset / alignment * alignment;
  VkDeviceSize range = span.offset - aligned + span.count * 4;
  if (range > device.limits().maxStorageBufferRange)
    throw Error(ErrorCode::LimitExceeded,
                "a binding of " + std::to_string(range) +
                    " bytes exceeds maxStorageBufferRange (" +
                    std::to_string(device.limits().maxStorageBufferRange) +
                    "); the op must be chunked");
  BoundSpan bound;
  bound.binding = {span.buffer, aligned, range, written};
  bound.base = static_cast<uint32_t>((span.offset - aligned) / 4);
  return bound;
}

}  // namespace vkdps::ops
