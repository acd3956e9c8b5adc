// A VkBuffer placed in memory from the MemoryAllocator. Every buffer can be
// bound as a storage buffer or a uniform texel buffer (shaders read their hot
// inputs through texel buffers, which are much faster on lavapipe), and is a
// transfer source and destination so it can be staged either way.
#pragma once

#include <vulkan/vulkan.h>

#include "vk/memory_allocator.hpp"

namespace vkdps::vk {

// lavapipe (Mesa 22.3) compiles a variant of a compute pipeline for each combination of the
// static state of the texel buffers bound to it: each view's format, whether its VkBuffer's
// size is a power of two, and bits 8-15 of the view's byte range, which llvmpipe reads as a
// mip level count (pipe_sampler_view's union). Left alone, a pipeline bound to tensors of new
// sizes compiles again, which for the F(4x4) Winograd kernel costs seconds of LLVM
// (bench/README.md). So every binding keeps that state fixed: a Buffer's
// VkBuffer size is never a power of two, CommandRecorder widens a view whose range has those
// bits zero by kTexelViewSlack, into the slack every Buffer has past size() (holding no data),
// and a texel binding a shader does not read takes the format it has when read
// (ops::unused_texels).
inline constexpr VkDeviceSize kTexelViewSlack = 256;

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
