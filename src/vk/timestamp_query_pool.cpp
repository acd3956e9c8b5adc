#include "vk/timestamp_query_pool.hpp"

#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"

namespace vkdps::vk {

TimestampQueryPool::TimestampQueryPool(const Device& device, uint32_t count) : device_(device), count_(count) {
  if (!device.timestamps_supported())
    throw Error(ErrorCode::Vulkan, "device '" + device.info().name + "' has no timestamp queries on its compute queue");
  VkQueryPoolCreateInfo info{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
  info.queryType = VK_QUERY_TYPE_TIMESTAMP;
  info.queryCount = count;
  check(create_unless_host_fault([&] { return vkCreateQueryPool(device.handle(), &info, nullptr, &pool_); }),
        "vkCreateQueryPool");
}

TimestampQueryPool::~TimestampQueryPool() { vkDestroyQueryPool(device_.handle(), pool_, nullptr); }

std::vector<double> TimestampQueryPool::read_seconds(uint32_t written) const {
  std::vector<uint64_t> ticks(written);
  if (written == 0) return {};
  check(vkGetQueryPoolResults(device_.handle(), pool_, 0, written, ticks.size() * sizeof(uint64_t), ticks.data(),
                              sizeof(uint64_t), VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT),
        "vkGetQueryPoolResults");
  std::vector<double> seconds(written);
  const double period = device_.timestamp_period_ns() * 1e-9;
  for (uint32_t i = 0; i < written; ++i) seconds[i] = static_cast<double>(ticks[i] - ticks[0]) * period;
  return seconds;
}

}  // namespace vkdps::vk
