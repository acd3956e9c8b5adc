#include "vk/device.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>

#include "vk/check.hpp"
#include "vk/instance.hpp"

namespace vkdps::vk {
namespace {

const char* type_name(VkPhysicalDeviceType type) {
  switch (type) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU:
      return "discrete";
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU:
      return "integrated";
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU:
      return "virtual";
    case VK_PHYSICAL_DEVICE_TYPE_CPU:
      return "cpu";
    default:
      return "other";
  }
}

int type_rank(const std::string& type) {
  if (type == "discrete") return 0;
  if (type == "integrated") return 1;
  if (type == "virtual") return 2;
  if (type == "cpu") return 3;
  return 4;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string describe(const std::vector<PhysicalDeviceInfo>& devices) {
  if (devices.empty()) return "no Vulkan devices are present";
  std::string text = "available devices:";
  for (const auto& d : devices) text += " [" + std::to_string(d.index) + "] " + d.name + " (" + d.type + ")";
  return text;
}

std::vector<VkQueueFamilyProperties> queue_families(VkPhysicalDevice physical) {
  uint32_t family_count = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(physical, &family_count, nullptr);
  std::vector<VkQueueFamilyProperties> families(family_count);
  vkGetPhysicalDeviceQueueFamilyProperties(physical, &family_count, families.data());
  return families;
}

// A compute-only family (async compute on discrete GPUs), else any with compute; -1 if none.
int choose_compute_family(const std::vector<VkQueueFamilyProperties>& families) {
  for (size_t f = 0; f < families.size(); ++f) {
    bool compute = families[f].queueFlags & VK_QUEUE_COMPUTE_BIT;
    bool graphics = families[f].queueFlags & VK_QUEUE_GRAPHICS_BIT;
    if (compute && !graphics) return static_cast<int>(f);
  }
  for (size_t f = 0; f < families.size(); ++f)
    if (families[f].queueFlags & VK_QUEUE_COMPUTE_BIT) return static_cast<int>(f);
  return -1;
}

}  // namespace

std::vector<PhysicalDeviceInfo> list_physical_devices(const Instance& instance) {
  std::vector<PhysicalDeviceInfo> result;
  auto handles = instance.physical_devices();
  for (uint32_t i = 0; i < handles.size(); ++i) {
    VkPhysicalDeviceDriverProperties driver{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
    VkPhysicalDeviceIDProperties ids{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_ID_PROPERTIES};
    driver.pNext = &ids;
    VkPhysicalDeviceProperties2 props{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
    props.pNext = &driver;
    vkGetPhysicalDeviceProperties2(handles[i], &props);
    VkPhysicalDeviceMemoryProperties memory;
    vkGetPhysicalDeviceMemoryProperties(handles[i], &memory);
    PhysicalDeviceInfo info;
    info.index = i;
    info.handle = handles[i];
    info.name = props.properties.deviceName;
    info.type = type_name(props.properties.deviceType);
    info.driver = std::string(driver.driverName) + " " + driver.driverInfo;
    info.api_version = props.properties.apiVersion;
    info.driver_id = driver.driverID;
    info.driver_info = driver.driverInfo;
    info.driver_version = props.properties.driverVersion;
    std::copy(std::begin(ids.deviceUUID), std::end(ids.deviceUUID), info.device_uuid.begin());
    for (uint32_t h = 0; h < memory.memoryHeapCount; ++h)
      if (memory.memoryHeaps[h].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT)
        info.device_local_bytes += memory.memoryHeaps[h].size;
    result.push_back(info);
  }
  return result;
}

PhysicalDeviceInfo select_physical_device(const Instance& instance, const std::string& selector) {
  auto devices = list_physical_devices(instance);
  if (devices.empty())
    throw Error(ErrorCode::NoDevice,
                "no Vulkan device found (on a machine without a GPU install mesa-vulkan-drivers "
                "to get lavapipe)");
  std::string wanted = selector;
  if (wanted.empty()) {
    const char* env = std::getenv("VKDPS_DEVICE");
    if (env != nullptr) wanted = env;
  }
  if (wanted.empty()) {
    return *std::min_element(devices.begin(), devices.end(),
                             [](const auto& a, const auto& b) { return type_rank(a.type) < type_rank(b.type); });
  }
  bool numeric = std::all_of(wanted.begin(), wanted.end(), [](unsigned char c) { return std::isdigit(c); });
  if (numeric) {
    unsigned long index = std::strtoul(wanted.c_str(), nullptr, 10);
    if (index < devices.size()) return devices[index];
    throw Error(ErrorCode::NoDevice, "device index " + wanted + " is out of range; " + describe(devices));
  }
  for (const auto& d : devices)
    if (lower(d.name).find(lower(wanted)) != std::string::npos) return d;
  throw Error(ErrorCode::NoDevice, "no device name contains '" + wanted + "'; " + describe(devices));
}

void check_device_requirements(VkPhysicalDevice physical) {
  VkPhysicalDeviceProperties props;
  vkGetPhysicalDeviceProperties(physical, &props);
  const std::string name = props.deviceName;
  if (VK_API_VERSION_MAJOR(props.apiVersion) == 1 && VK_API_VERSION_MINOR(props.apiVersion) < 1)
    throw Error(ErrorCode::NoDevice,
                "device '" + name + "' supports only Vulkan 1.0; vkdps needs 1.1 (vkCmdDispatchBase)");
  for (VkFormat format : {VK_FORMAT_R32_SFLOAT, VK_FORMAT_R32G32B32A32_SFLOAT}) {
    VkFormatProperties fp;
    vkGetPhysicalDeviceFormatProperties(physical, format, &fp);
    if (!(fp.bufferFeatures & VK_FORMAT_FEATURE_UNIFORM_TEXEL_BUFFER_BIT))
      throw Error(ErrorCode::NoDevice, "device '" + name + "' cannot read " +
                                           (format == VK_FORMAT_R32_SFLOAT ? "R32_SFLOAT" : "R32G32B32A32_SFLOAT") +
                                           " uniform texel buffers, which vkdps's convolutions need");
  }
  if (props.limits.maxStorageBufferRange < (16u << 20))
    throw Error(ErrorCode::NoDevice, "device '" + name + "' binds at most " +
                                         std::to_string(props.limits.maxStorageBufferRange) +
                                         " bytes per storage buffer; vkdps needs 16 MiB");
}

void Device::query_properties() {
  vkGetPhysicalDeviceProperties(physical_.handle, &properties_);
  vkGetPhysicalDeviceMemoryProperties(physical_.handle, &memory_);
  VkPhysicalDeviceMaintenance3Properties maintenance3{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_MAINTENANCE_3_PROPERTIES};
  VkPhysicalDeviceSubgroupProperties subgroup{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  maintenance3.pNext = &subgroup;
  VkPhysicalDeviceProperties2 props2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  props2.pNext = &maintenance3;
  vkGetPhysicalDeviceProperties2(physical_.handle, &props2);
  max_allocation_size_ = maintenance3.maxMemoryAllocationSize;
  subgroup_size_ = subgroup.subgroupSize;
  subgroup_shuffle_ = (subgroup.supportedStages & VK_SHADER_STAGE_COMPUTE_BIT) &&
                      (subgroup.supportedOperations & VK_SUBGROUP_FEATURE_SHUFFLE_BIT);
}

Device::Device(const PhysicalDeviceInfo& physical, VkDevice device, VkQueue queue, uint32_t queue_family)
    : physical_(physical), device_(device), queue_(queue), queue_family_(queue_family), owns_device_(false) {
  if (device == VK_NULL_HANDLE || queue == VK_NULL_HANDLE)
    throw Error(ErrorCode::InvalidArgument, "an adopted device needs a VkDevice and a VkQueue");
  check_device_requirements(physical.handle);
  query_properties();
  const std::vector<VkQueueFamilyProperties> families = queue_families(physical_.handle);
  if (queue_family >= families.size() || !(families[queue_family].queueFlags & VK_QUEUE_COMPUTE_BIT))
    throw Error(ErrorCode::InvalidArgument,
                "queue family " + std::to_string(queue_family) + " of the adopted device does not support compute");
  timestamp_valid_bits_ = families[queue_family].timestampValidBits;
}

Device::Device(const Instance&, const PhysicalDeviceInfo& physical) : physical_(physical) {
  check_device_requirements(physical.handle);
  query_properties();

  const std::vector<VkQueueFamilyProperties> families = queue_families(physical_.handle);
  const int chosen = choose_compute_family(families);
  if (chosen < 0) throw Error(ErrorCode::NoDevice, "device '" + physical_.name + "' has no compute queue");
  queue_family_ = static_cast<uint32_t>(chosen);
  timestamp_valid_bits_ = families[queue_family_].timestampValidBits;

  float priority = 1.0f;
  VkDeviceQueueCreateInfo queue_info{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  queue_info.queueFamilyIndex = queue_family_;
  queue_info.queueCount = 1;
  queue_info.pQueuePriorities = &priority;
  VkDeviceCreateInfo info{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  info.queueCreateInfoCount = 1;
  info.pQueueCreateInfos = &queue_info;
  check(vkCreateDevice(physical_.handle, &info, nullptr, &device_), "vkCreateDevice");
  vkGetDeviceQueue(device_, queue_family_, 0, &queue_);
}

Device::~Device() {
  if (owns_device_ && device_ != VK_NULL_HANDLE) {
    vkDeviceWaitIdle(device_);
    vkDestroyDevice(device_, nullptr);
  }
}

void Device::submit(const VkSubmitInfo& info, VkFence fence) const {
  std::lock_guard<std::mutex> lock(queue_mutex_);
  check(vkQueueSubmit(queue_, 1, &info, fence), "vkQueueSubmit");
}

}  // namespace vkdps::vk
