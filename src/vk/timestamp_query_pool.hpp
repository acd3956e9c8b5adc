// GPU timestamps: a query pool the recorder writes into between dispatches,
// read back in seconds once the submission has completed.
#pragma once

#include <vulkan/vulkan.h>

#include <vector>

namespace vkdps::vk {

class Device;

class TimestampQueryPool {
 public:
  TimestampQueryPool(const Device& device, uint32_t count);
  ~TimestampQueryPool();
  TimestampQueryPool(const TimestampQueryPool&) = delete;
  TimestampQueryPool& operator=(const TimestampQueryPool&) = delete;

  VkQueryPool handle() const { return pool_; }
  uint32_t count() const { return count_; }
  // Seconds of every written query relative to query 0; waits for the results.
  std::vector<double> read_seconds(uint32_t written) const;

 private:
  const Device& device_;
  VkQueryPool pool_ = VK_NULL_HANDLE;
  uint32_t count_;
};

}  // namespace vkdps::vk
