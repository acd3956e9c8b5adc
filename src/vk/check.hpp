// Turns a failing VkResult into a vkdps::Error whose code says what kind of
// failure it was, so callers can tell out-of-memory from device-lost.
#pragma once

#include <vulkan/vulkan.h>

#include <string>

#include "vkdps/error.hpp"

namespace vkdps::vk {

const char* result_name(VkResult result);

[[noreturn]] void throw_vk_error(VkResult result, const char* what);

inline void check(VkResult result, const char* what) {
  if (result != VK_SUCCESS) throw_vk_error(result, what);
}

}  // namespace vkdps::vk
