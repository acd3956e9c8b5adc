// Test-only fault injection: makes the n-th device allocation, host-side
// Vulkan object creation or queue wait fail as a real driver would, so tests
// can check that every failure surfaces as a clean vkdps::Error with nothing
// leaked. Armed from tests via arm_fault(), or for whole programs (the CLI) via
// VKDPS_FAULT=<kind>:<n>, kind one of device_alloc, host_alloc, device_lost.
// Costs one relaxed atomic load when nothing is armed.
#pragma once

namespace vkdps::vk {

enum class Fault { DeviceAllocation, HostAllocation, DeviceLost };

// The `countdown`-th occurrence (1 = the next one) of `fault` fails, once.
void arm_fault(Fault fault, int countdown);
void disarm_faults();
// Called at each place the fault can happen; true when it must fail now.
bool fault_fires(Fault fault);

}  // namespace vkdps::vk
