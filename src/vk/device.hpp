// A logical device with one compute queue, chosen among the instance's
// physical devices by index or name, or by type preference when unnamed.
#pragma once

#include <vulkan/vulkan.h>

#include <array>
#include <mutex>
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
  VkDriverId driver_id = VkDriverId(0);
  std::string driver_info;      // the driver's version string (lavapipe: "Mesa 22.3.6 (LLVM 15.0.6)")
  uint32_t driver_version = 0;  // the driver's own encoding (lavapipe: always 1)
  std::array<uint8_t, VK_UUID_SIZE> device_uuid{};
};

std::vector<PhysicalDeviceInfo> list_physical_devices(const Instance& instance);

// Picks a device. `selector` is an index ("0"), a case-insensitive name
// substring ("llvmpipe", "nvidia"), or empty. When empty, the environment
// variable VKDPS_DEVICE is used; when that is unset too, the first discrete
// GPU, else integrated, else virtual, else CPU device. Throws NoDevice with the
// list of available devices when nothing matches.
PhysicalDeviceInfo select_physical_device(const Instance& instance, const std::string& selector);

// Throws NoDevice naming what `physical` lacks for vkdps: Vulkan 1.1
// (vkCmdDispatchBase), uniform texel buffers of R32_SFLOAT and
// R32G32B32A32_SFLOAT, storage buffers of at least 16 MiB per binding.
void check_device_requirements(VkPhysicalDevice physical);

class Device {
 public:
  // Creates a logical device with one compute queue on `physical`.
  Device(const Instance& instance, const PhysicalDeviceInfo& physical);
  // Adopts the application's device and queue; never destroys them.
  Device(const PhysicalDeviceInfo& physical, VkDevice device, VkQueue queue, uint32_t queue_family);
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  VkDevice handle() const { return device_; }
  VkPhysicalDevice physical() const { return physical_.handle; }
  const PhysicalDeviceInfo& info() const { return physical_; }
  VkQueue queue() const { return queue_; }
  // vkQueueSubmit under a lock: a VkQueue must be externally synchronised, and
  // several engines (threads) may share this device's queue.
  void submit(const VkSubmitInfo& info, VkFence fence) const;
  uint32_t queue_family() const { return queue_family_; }
  const VkPhysicalDeviceLimits& limits() const { return properties_.limits; }
  const VkPhysicalDeviceMemoryProperties& memory_properties() const { return memory_; }
  bool timestamps_supported() const { return timestamp_valid_bits_ > 0; }
  float timestamp_period_ns() const { return properties_.limits.timestampPeriod; }
  // Largest single allocation the driver accepts (maxMemoryAllocationSize).
  VkDeviceSize max_allocation_size() const { return max_allocation_size_; }
  // The subgroup size, and whether compute shaders may shuffle within a subgroup.
  uint32_t subgroup_size() const { return subgroup_size_; }
  bool subgroup_shuffle() const { return subgroup_shuffle_; }

 private:
  PhysicalDeviceInfo physical_;
  VkPhysicalDeviceProperties properties_{};
  VkPhysicalDeviceMemoryProperties memory_{};
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  uint32_t queue_family_ = 0;
  uint32_t timestamp_valid_bits_ = 0;
  VkDeviceSize max_allocation_size_ = 0;
  uint32_t subgroup_size_ = 0;
  bool subgroup_shuffle_ = false;
  bool owns_device_ = true;
  mutable std::mutex queue_mutex_;

  void query_properties();
};

}  // namespace vkdps::vk
