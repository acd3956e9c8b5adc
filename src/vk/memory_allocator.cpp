#include "vk/memory_allocator.hpp"

#include <algorithm>
#include <new>
#include <string>

#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"

namespace vkdps::vk {
namespace {

VkDeviceSize align_up(VkDeviceSize value, VkDeviceSize alignment) {
  return (value + alignment - 1) / alignment * alignment;
}

}  // namespace

MemoryAllocator::MemoryAllocator(const Device& device, VkDeviceSize block_size)
    : device_(device), block_size_(block_size) {}

MemoryAllocator::~MemoryAllocator() {
  for (auto& block : blocks_) {
    if (!block) continue;
    if (block->mapped) vkUnmapMemory(device_.handle(), block->memory);
    vkFreeMemory(device_.handle(), block->memory, nullptr);
  }
}

uint32_t MemoryAllocator::find_memory_type(uint32_t type_bits, MemoryKind kind) const {
  const auto& props = device_.memory_properties();
  auto pick = [&](VkMemoryPropertyFlags required) -> int {
    for (uint32_t i = 0; i < props.memoryTypeCount; ++i)
      if ((type_bits & (1u << i)) && (props.memoryTypes[i].propertyFlags & required) == required)
        return static_cast<int>(i);
    return -1;
  };
  int type = -1;
  if (kind == MemoryKind::DeviceLocal) {
    type = pick(VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
    if (type < 0) type = pick(0);
  } else {
    type = pick(VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT |
                VK_MEMORY_PROPERTY_HOST_CACHED_BIT);
    if (type < 0) type = pick(VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
  }
  if (type < 0) throw Error(ErrorCode::Vulkan, "no suitable Vulkan memory type for a buffer");
  return static_cast<uint32_t>(type);
}

bool MemoryAllocator::try_place(Block& block, VkDeviceSize size, VkDeviceSize alignment, VkDeviceSize* offset) {
  for (auto it = block.free_ranges.begin(); it != block.free_ranges.end(); ++it) {
    VkDeviceSize start = align_up(it->first, alignment);
    VkDeviceSize end = it->first + it->second;
    if (start + size > end) continue;
    // The rest of the range is inserted before the range shrinks or goes, so
    // that a failed insertion (host memory exhausted) leaves the block as it was.
    if (start + size < end) block.free_ranges.emplace(start + size, end - (start + size));
    if (start > it->first)
      it->second = start - it->first;
    else
      block.free_ranges.erase(it);
    block.used += size;
    *offset = start;
    return true;
  }
  return false;
}

Allocation MemoryAllocator::allocate(const VkMemoryRequirements& requirements, MemoryKind kind) {
  std::lock_guard<std::mutex> lock(mutex_);
  // Injected failures hit every allocation, also those a block could serve.
  if (fault_fires(Fault::DeviceAllocation))
    throw_vk_error(VK_ERROR_OUT_OF_DEVICE_MEMORY,
                   ("allocating " + std::to_string(requirements.size) + " bytes").c_str());
  uint32_t type = find_memory_type(requirements.memoryTypeBits, kind);
  VkDeviceSize alignment = std::max<VkDeviceSize>(requirements.alignment, 64);
  VkDeviceSize size = align_up(requirements.size, alignment);
  for (uint32_t i = 0; i < blocks_.size(); ++i) {
    if (!blocks_[i] || blocks_[i]->memory_type != type) continue;
    VkDeviceSize offset = 0;
    if (try_place(*blocks_[i], size, alignment, &offset)) return allocation_in(i, offset, size);
  }
  const uint32_t index = add_block(type, size);
  VkDeviceSize offset = 0;
  try_place(*blocks_[index], size, alignment, &offset);
  return allocation_in(index, offset, size);
}

Allocation MemoryAllocator::allocation_in(uint32_t index, VkDeviceSize offset, VkDeviceSize size) const {
  const Block& block = *blocks_[index];
  Allocation a;
  a.memory = block.memory;
  a.offset = offset;
  a.size = size;
  a.block = index;
  a.memory_type = block.memory_type;
  a.mapped = block.mapped ? static_cast<char*>(block.mapped) + offset : nullptr;
  return a;
}

VkDeviceSize MemoryAllocator::new_block_size(VkDeviceSize size) const {
  const VkDeviceSize max_size = device_.max_allocation_size();
  VkDeviceSize new_size = std::max(block_size_, size);
  if (new_size > max_size && max_size > 0) {
    if (size > max_size)
      throw Error(ErrorCode::LimitExceeded, "a buffer of " + std::to_string(size) +
                                                " bytes exceeds the device's maximum "
                                                "allocation size of " +
                                                std::to_string(max_size) + " bytes");
    new_size = max_size;
  }
  return new_size;
}

uint32_t MemoryAllocator::add_block(uint32_t type, VkDeviceSize size) {
  VkDeviceSize new_size = new_block_size(size);
  VkMemoryAllocateInfo info{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  info.allocationSize = new_size;
  info.memoryTypeIndex = type;
  // The host memory the new block needs is allocated before its device memory,
  // so that exhausted host memory cannot leak the VkDeviceMemory: the block, its
  // free range (sized below) and its slot in blocks_ (a null one is a free slot).
  auto block = std::make_unique<Block>();
  block->free_ranges[0] = 0;
  uint32_t index = 0;
  while (index < blocks_.size() && blocks_[index]) ++index;
  if (index == blocks_.size()) blocks_.emplace_back();
  VkResult result = vkAllocateMemory(device_.handle(), &info, nullptr, &block->memory);
  if (result != VK_SUCCESS && new_size > size) {
    // Fragmented or nearly full heap: retry with exactly what is needed.
    info.allocationSize = new_size = size;
    result = vkAllocateMemory(device_.handle(), &info, nullptr, &block->memory);
  }
  if (result != VK_SUCCESS)
    throw_vk_error(result, ("vkAllocateMemory(" + std::to_string(new_size) + " bytes)").c_str());
  block->size = new_size;
  block->memory_type = type;
  block->free_ranges.begin()->second = new_size;
  const auto flags = device_.memory_properties().memoryTypes[type].propertyFlags;
  // Map only coherent memory: the host paths then need no flush or invalidate.
  const VkMemoryPropertyFlags mappable = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
  if ((flags & mappable) == mappable) {
    result = vkMapMemory(device_.handle(), block->memory, 0, VK_WHOLE_SIZE, 0, &block->mapped);
    if (result != VK_SUCCESS) {
      vkFreeMemory(device_.handle(), block->memory, nullptr);
      throw_vk_error(result, "vkMapMemory");
    }
  }
  allocated_ += new_size;
  peak_ = std::max(peak_, allocated_);
  blocks_[index] = std::move(block);
  return index;
}

void MemoryAllocator::free(const Allocation& allocation) noexcept {
  if (allocation.memory == VK_NULL_HANDLE) return;
  std::lock_guard<std::mutex> lock(mutex_);
  Block& block = *blocks_[allocation.block];
  auto& ranges = block.free_ranges;
  // Buffers are freed by destructors, so this must not throw: the range joins a
  // free neighbour in place, or reuses the node of the one after it, and only a
  // range with no free neighbour needs a new node. Should that allocation fail
  // (host memory exhausted), the range stays unusable until the block is empty
  // and released whole; `used` is right either way.
  const VkDeviceSize start = allocation.offset;
  VkDeviceSize size = allocation.size;
  std::map<VkDeviceSize, VkDeviceSize>::node_type node;
  auto next = ranges.lower_bound(start);
  if (next != ranges.end() && start + size == next->first) {
    size += next->second;
    const auto after = std::next(next);
    node = ranges.extract(next);
    next = after;
  }
  const auto prev = next == ranges.begin() ? ranges.end() : std::prev(next);
  if (prev != ranges.end() && prev->first + prev->second == start) {
    prev->second += size;
  } else if (node) {
    node.key() = start;
    node.mapped() = size;
    ranges.insert(std::move(node));
  } else {
    try {
      ranges.emplace(start, size);
    } catch (const std::bad_alloc&) {
    }
  }
  block.used -= allocation.size;
  if (block.used == 0) {
    // Give empty blocks back so the reported footprint follows the live set.
    if (block.mapped) vkUnmapMemory(device_.handle(), block.memory);
    vkFreeMemory(device_.handle(), block.memory, nullptr);
    allocated_ -= block.size;
    blocks_[allocation.block].reset();
  }
}

VkDeviceSize MemoryAllocator::allocated_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return allocated_;
}

VkDeviceSize MemoryAllocator::peak_allocated_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return peak_;
}

void MemoryAllocator::reset_peak() {
  std::lock_guard<std::mutex> lock(mutex_);
  peak_ = allocated_;
}

}  // namespace vkdps::vk
