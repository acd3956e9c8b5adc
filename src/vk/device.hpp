// A logical device with one compute queue, chosen among the instance's
// physical devices by index or name, or by type preference when unnamed.
#pragma once

#include <vulkan/vulkan.h>

#include <string>
#include <vector>

namespace vkdps::vk {

class Instance;

struct PhysicalDeviceInfo {
  uint32_t index = 0;
  VkPhysicalDevice handle = VK_NULL_HANDLE;
  std::string name;
  std::string type;    // "discrete", "integrated", "virtual", "cpu", "other"
  std::string driver;  // driver name and info, e.g. "llvmpipe Mesa 22.3.6 (LLVM 15.0.6)"
  uint64_t device_local_bytes = 0;
  uint32_t api_version = 0;
};

std::vector<PhysicalDeviceInfo> list_physical_devices(const Instance& instance);

// Picks a device. `selector` is an index ("0"), a case-insensitive name
// substring ("llvmpipe", "nvidia"), or empty. When empty, the environment
// variable VKDPS_DEVICE is used; when that is unset too, the first discrete
// GPU, else integrated, else virtual, else CPU device. Throws NoDevice with the
// list of available devices when nothing matches.
PhysicalDeviceInfo select_physical_device(const Instance& instance, const std::string& selector);

class Device {
 public:
  Device(const Instance& instance, const PhysicalDeviceInfo& physical);
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  VkDevice handle() const { return device_; }
  VkPhysicalDevice physical() const { return physical_.handle; }
  const PhysicalDeviceInfo& info() const { return physical_; }
  VkQueue queue() const { return queue_; }
  uint32_t queue_family() const { return queue_family_; }
  const VkPhysicalDeviceLimits& limits() const { return properties_.limits; }
  const VkPhysicalDeviceMemoryProperties& memory_properties() const { return memory_; }
  uint32_t subgroup_size() const { return subgroup_size_; }
  bool timestamps_supported() const { return timestamp_valid_bits_ > 0; }
  float timestamp_period_ns() const { return properties_.limits.timestampPeriod; }
  // Largest single allocation the driver accepts (maxMemoryAllocationSize).
  VkDeviceSize max_allocation_size() const { return max_allocation_size_; }

 private:
  PhysicalDeviceInfo physical_;
  VkPhysicalDeviceProperties properties_{};
  VkPhysicalDeviceMemoryProperties memory_{};
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  uint32_t queue_family_ = 0;
  uint32_t subgroup_size_ = 0;
  uint32_t timestamp_valid_bits_ = 0;
  VkDeviceSize max_allocation_size_ = 0;
};

}  // namespace vkdps::vk
