// Sub-allocates buffer memory from large VkDeviceMemory blocks, so a forward
// pass makes a handful of vkAllocateMemory calls instead of one per tensor.
// Tracks live and peak bytes so runs can report their device footprint.
#pragma once

#include <vulkan/vulkan.h>

#include <map>
#include <memory>
#include <mutex>
#include <vector>

namespace vkdps::vk {

class Device;

enum class MemoryKind {
  DeviceLocal,  // fastest for the device; host-visible too on lavapipe and UMA devices
  HostStaging,  // host-visible and coherent, for uploads and downloads
};

struct Allocation {
  VkDeviceMemory memory = VK_NULL_HANDLE;
  VkDeviceSize offset = 0;
  VkDeviceSize size = 0;
  void* mapped = nullptr;  // non-null when the memory is host-visible
  uint32_t block = 0;      // internal: index of the owning block
  uint32_t memory_type = 0;
};

class MemoryAllocator {
 public:
  explicit MemoryAllocator(const Device& device, VkDeviceSize block_size = 64ull << 20);
  ~MemoryAllocator();
  MemoryAllocator(const MemoryAllocator&) = delete;
  MemoryAllocator& operator=(const MemoryAllocator&) = delete;

  Allocation allocate(const VkMemoryRequirements& requirements, MemoryKind kind);
  void free(const Allocation& allocation) noexcept;  // from destructors: never throws

  // Bytes of VkDeviceMemory currently allocated, and the most ever at once.
  VkDeviceSize allocated_bytes() const;
  VkDeviceSize peak_allocated_bytes() const;
  void reset_peak();

 private:
  struct Block {
    VkDeviceMemory memory = VK_NULL_HANDLE;
    VkDeviceSize size = 0;
    uint32_t memory_type = 0;
    void* mapped = nullptr;
    std::map<VkDeviceSize, VkDeviceSize> free_ranges;  // offset -> size, coalesced
    VkDeviceSize used = 0;
  };

  uint32_t find_memory_type(uint32_t type_bits, MemoryKind kind) const;
  bool try_place(Block& block, VkDeviceSize size, VkDeviceSize alignment, VkDeviceSize* offset);
  // The allocation of `size` bytes at `offset` in block `index`.
  Allocation allocation_in(uint32_t index, VkDeviceSize offset, VkDeviceSize size) const;
  // The size of a new block that holds `size` bytes: block_size_, within the device's maximum
  // allocation size; throws LimitExceeded for a `size` above that maximum.
  VkDeviceSize new_block_size(VkDeviceSize size) const;
  // A new block of memory type `type` with room for `size` bytes, mapped where coherent; its index.
  uint32_t add_block(uint32_t type, VkDeviceSize size);

  const Device& device_;
  VkDeviceSize block_size_;
  mutable std::mutex mutex_;
  std::vector<std::unique_ptr<Block>> blocks_;  // null entries are released blocks
  VkDeviceSize allocated_ = 0;
  VkDeviceSize peak_ = 0;
};

}  // namespace vkdps::vk
