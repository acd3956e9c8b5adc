#include "vk/fault_injection.hpp"

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>

namespace vkdps::vk {
namespace {

constexpr int kFaults = 3;
std::atomic<int> countdown[kFaults];
std::atomic<bool> any_armed{false};

const char* const kNames[kFaults] = {"device_alloc", "host_alloc", "device_lost"};

// VKDPS_FAULT is read once, on first use.
void arm_from_environment() {
  static const bool done = [] {
    const char* env = std::getenv("VKDPS_FAULT");
    if (env == nullptr) return true;
    std::string spec(env);
    const auto colon = spec.find(':');
    const std::string kind = spec.substr(0, colon);
    const int n = colon == std::string::npos ? 1 : std::atoi(spec.c_str() + colon + 1);
    for (int f = 0; f < kFaults; ++f)
      if (kind == kNames[f]) arm_fault(static_cast<Fault>(f), n > 0 ? n : 1);
    return true;
  }();
  (void)done;
}

}  // namespace

void arm_fault(Fault fault, int n) {
  countdown[static_cast<int>(fault)].store(n);
  any_armed.store(true);
}

void disarm_faults() {
  for (auto& c : countdown) c.store(0);
  any_armed.store(false);
}

bool fault_fires(Fault fault) {
  arm_from_environment();
  if (!any_armed.load(std::memory_order_relaxed)) return false;
  auto& c = countdown[static_cast<int>(fault)];
  int value = c.load();
  while (value > 0) {
    if (c.compare_exchange_weak(value, value - 1)) return value == 1;
  }
  return false;
}

}  // namespace vkdps::vk
