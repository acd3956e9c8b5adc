// Test-only fault injection: makes the n-th device allocation, host-side
// Vulkan object creation (buffer, buffer view, descriptor set layout, pipeline
// layout, shader module, pipeline, pipeline cache, descriptor pool and set,
// command pool and buffer, fence, query pool) or queue wait fail as a real
// driver would, so tests can check that every failure surfaces as a clean
// vkdps::Error with nothing leaked. Armed from tests via arm_fault(), or for whole programs (the CLI) via
// VKDPS_FAULT=<kind>:<n>, kind one of device_alloc, host_alloc, device_lost.
// Costs one relaxed atomic load when nothing is armed.
#pragma once

#include <vulkan/vulkan.h>

namespace vkdps::vk {

enum class Fault { DeviceAllocation, HostAllocation, DeviceLost };

// The `countdown`-th occurrence (1 = the next one) of `fault` fails, once.
void arm_fault(Fault fault, int countdown);
void disarm_faults();
// Called at each place the fault can happen; true when it must fail now.
bool fault_fires(Fault fault);

// What `create()` returns, or VK_ERROR_OUT_OF_HOST_MEMORY without calling it
// when a host-object fault fires now: the caller's own error path then runs,
// as it would for a real failure of that call.
template <typename Create>
VkResult create_unless_host_fault(Create&& create) {
  return fault_fires(Fault::HostAllocation) ? VK_ERROR_OUT_OF_HOST_MEMORY : create();
}

}  // namespace vkdps::vk
