// The Vulkan instance, optionally with the Khronos validation layer and a
// debug messenger that records every warning and error it reports.
#pragma once

#include <vulkan/vulkan.h>

#include <atomic>
#include <mutex>
#include <string>
#include <vector>

#include "vk/lavapipe_settings.hpp"

namespace vkdps::vk {

struct InstanceOptions {
  bool validation = false;       // enable VK_LAYER_KHRONOS_validation + messenger
  bool sync_validation = false;  // also enable synchronization validation
  bool print_messages = true;    // echo validation messages to stderr as they arrive
  // lavapipe's vector width follows the first instance's (configure_lavapipe_environment).
  LavapipeWorkload lavapipe_workload = LavapipeWorkload::Convolutions;
};

class Instance {
 public:
  explicit Instance(const InstanceOptions& options);
  // Adopts the application's instance; never destroys it. No messenger: the
  // application owns its validation setup.
  explicit Instance(VkInstance adopted);
  ~Instance();
  Instance(const Instance&) = delete;
  Instance& operator=(const Instance&) = delete;

  VkInstance handle() const { return instance_; }
  std::vector<VkPhysicalDevice> physical_devices() const;

  bool validation_enabled() const { return messenger_ != VK_NULL_HANDLE; }
  // Number of warning/error messages the validation layer has reported so far.
  size_t validation_message_count() const { return message_count_.load(); }
  std::vector<std::string> validation_messages() const;

 private:
  static VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                   VkDebugUtilsMessageTypeFlagsEXT types,
                                                   const VkDebugUtilsMessengerCallbackDataEXT* data, void* user);

  VkInstance instance_ = VK_NULL_HANDLE;
  VkDebugUtilsMessengerEXT messenger_ = VK_NULL_HANDLE;
  bool print_messages_ = true;
  bool owns_instance_ = true;
  std::atomic<size_t> message_count_{0};
  mutable std::mutex messages_mutex_;
  std::vector<std::string> messages_;
};

}  // namespace vkdps::vk
