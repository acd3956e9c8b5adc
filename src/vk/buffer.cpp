#include "vk/buffer.hpp"

#include <utility>

#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"

namespace vkdps::vk {

namespace {

// The VkBuffer's size: size plus kTexelViewSlack, and never a power of two (buffer.hpp says why).
VkDeviceSize created_size(VkDeviceSize size) {
  VkDeviceSize created = size + kTexelViewSlack;
  if ((created & (created - 1)) == 0) created += kTexelViewSlack;
  return created;
}

}  // namespace

Buffer::Buffer(const Device& device, MemoryAllocator& allocator, VkDeviceSize size, MemoryKind kind)
    : device_(device.handle()), allocator_(&allocator), size_(size) {
  if (size == 0) throw Error(ErrorCode::InvalidArgument, "a buffer of 0 bytes was requested");
  VkBufferCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  info.size = created_size(size);
  info.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | VK_BUFFER_USAGE_UNIFORM_TEXEL_BUFFER_BIT |
               VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  info.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  check(create_unless_host_fault([&] { return vkCreateBuffer(device_, &info, nullptr, &buffer_); }), "vkCreateBuffer");
  VkMemoryRequirements requirements;
  vkGetBufferMemoryRequirements(device_, buffer_, &requirements);
  try {
    allocation_ = allocator.allocate(requirements, kind);
    check(vkBindBufferMemory(device_, buffer_, allocation_.memory, allocation_.offset), "vkBindBufferMemory");
  } catch (...) {
    release();
    throw;
  }
}

Buffer::~Buffer() { release(); }

Buffer::Buffer(Buffer&& other) noexcept { *this = std::move(other); }

Buffer& Buffer::operator=(Buffer&& other) noexcept {
  if (this != &other) {
    release();
    device_ = std::exchange(other.device_, VK_NULL_HANDLE);
    allocator_ = std::exchange(other.allocator_, nullptr);
    buffer_ = std::exchange(other.buffer_, VK_NULL_HANDLE);
    size_ = std::exchange(other.size_, 0);
    allocation_ = std::exchange(other.allocation_, Allocation{});
  }
  return *this;
}

void Buffer::release() {
  if (buffer_ != VK_NULL_HANDLE) vkDestroyBuffer(device_, buffer_, nullptr);
  if (allocator_ != nullptr && allocation_.memory != VK_NULL_HANDLE) allocator_->free(allocation_);
  buffer_ = VK_NULL_HANDLE;
  allocation_ = Allocation{};
}

}  // namespace vkdps::vk
