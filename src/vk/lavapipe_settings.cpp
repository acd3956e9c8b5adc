#include "vk/lavapipe_settings.hpp"

#include <vulkan/vulkan.h>

#include <cstdlib>
#include <mutex>
#include <vector>

namespace vkdps::vk {
namespace {

bool cpu_has_avx512() {
#if defined(__x86_64__) || defined(__i386__)
  return __builtin_cpu_supports("avx512f");
#else
  return false;
#endif
}

// lavapipe's own default: 256-bit vectors where the CPU has AVX, else 128.
int lavapipe_default_width() {
#if defined(__x86_64__) || defined(__i386__)
  return __builtin_cpu_supports("avx") ? 256 : 128;
#else
  return 128;
#endif
}

// The Mesa major version of the first lavapipe device a bare instance enumerates, 0 if none.
// The instance has no layers: it only reads properties, and its driver load is shared with
// the instance made next.
int probe_lavapipe_mesa_major() {
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.apiVersion = VK_API_VERSION_1_2;
  VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  info.pApplicationInfo = &app;
  VkInstance instance = VK_NULL_HANDLE;
  if (vkCreateInstance(&info, nullptr, &instance) != VK_SUCCESS) return 0;
  uint32_t count = 0;
  vkEnumeratePhysicalDevices(instance, &count, nullptr);
  std::vector<VkPhysicalDevice> devices(count);
  if (count > 0) vkEnumeratePhysicalDevices(instance, &count, devices.data());
  int major = 0;
  for (VkPhysicalDevice device : devices) {
    VkPhysicalDeviceDriverProperties driver{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
    VkPhysicalDeviceProperties2 properties{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
    properties.pNext = &driver;
    vkGetPhysicalDeviceProperties2(device, &properties);
    major = lavapipe_mesa_major(driver.driverID, driver.driverInfo);
    if (major != 0) break;
  }
  vkDestroyInstance(instance, nullptr);
  return major;
}

// Where Mesa keeps its shader cache when MESA_SHADER_CACHE_DIR is unset.
std::string default_cache_root() {
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg != nullptr && xdg[0] != '\0') return xdg;
  if (const char* home = std::getenv("HOME"); home != nullptr && home[0] != '\0') return std::string(home) + "/.cache";
  return {};
}

void configure_once(LavapipeWorkload workload) {
  int width = 0;
  if (const char* set = std::getenv("LP_NATIVE_VECTOR_WIDTH"); set != nullptr && set[0] != '\0') {
    width = std::atoi(set);
  } else {
    // The probe compiles nothing, so it may open whichever shader cache Mesa picks.
    if (cpu_has_avx512()) setenv("LP_NATIVE_VECTOR_WIDTH", "512", 1);
    width =
        cpu_has_avx512() ? preferred_lavapipe_width(probe_lavapipe_mesa_major(), workload) : lavapipe_default_width();
    // Stated even where it is lavapipe's own default, so that the width is known to all.
    setenv("LP_NATIVE_VECTOR_WIDTH", std::to_string(width).c_str(), 1);
  }
  const char* root = std::getenv("MESA_SHADER_CACHE_DIR");
  const std::string cache_root = root != nullptr && root[0] != '\0' ? root : default_cache_root();
  if (!cache_root.empty() && width > 0)
    setenv("MESA_SHADER_CACHE_DIR", lavapipe_cache_folder(cache_root, width).c_str(), 1);
}

}  // namespace

std::string lavapipe_cache_folder(const std::string& root, int width_bits) {
  return root + "/vkdps-lavapipe-" + std::to_string(width_bits);
}

int preferred_lavapipe_width(int mesa_major, LavapipeWorkload workload) {
  return workload == LavapipeWorkload::Convolutions && mesa_major <= 22 ? 512 : 256;
}

int lavapipe_mesa_major(VkDriverId driver, const std::string& driver_info) {
  const size_t at = driver_info.find("Mesa ");
  if (driver != VK_DRIVER_ID_MESA_LLVMPIPE || at == std::string::npos) return 0;
  return std::atoi(driver_info.c_str() + at + 5);
}

void configure_lavapipe_environment(LavapipeWorkload workload) {
  static std::once_flag once;
  std::call_once(once, configure_once, workload);
}

}  // namespace vkdps::vk
