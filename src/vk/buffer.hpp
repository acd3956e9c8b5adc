// A VkBuffer placed in memory from the MemoryAllocator. Every buffer can be
// bound as a storage buffer or a uniform texel buffer (shaders read their hot
// inputs through texel buffers, which are much faster on lavapipe), and is a
// transfer source and destination so it can be staged either way.
#pragma once

#include <vulkan/vulkan.h>

#include "vk/memory_allocator.hpp"

namespace vkdps::vk {

class Buffer {
 public:
  Buffer() = default;
  Buffer(const Device& device, MemoryAllocator& allocator, VkDeviceSize size, MemoryKind kind);
  ~Buffer();
  Buffer(Buffer&& other) noexcept;
  Buffer& operator=(Buffer&& other) noexcept;
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;

  VkBuffer handle() const { return buffer_; }
  VkDeviceSize size() const { return size_; }
  // Host pointer to the buffer's start, or null when the memory is not host-visible.
  void* mapped() const { return allocation_.mapped; }
  bool valid() const { return buffer_ != VK_NULL_HANDLE; }

 private:
  void release();

  VkDevice device_ = VK_NULL_HANDLE;
  MemoryAllocator* allocator_ = nullptr;
  VkBuffer buffer_ = VK_NULL_HANDLE;
  VkDeviceSize size_ = 0;
  Allocation allocation_;
};

}  // namespace vkdps::vk
