// Everything one Vulkan device needs to run vkdps: instance, device, memory
// allocator, pipeline cache, and host<->device copies that stage through
// host-visible memory only where the device memory is not mappable.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "vk/buffer.hpp"
#include "vk/command_recorder.hpp"
#include "vk/device.hpp"
#include "vk/instance.hpp"
#include "vk/memory_allocator.hpp"
#include "vk/pipeline.hpp"

namespace vkdps {

// The application's Vulkan objects, for a context that runs inside them.
struct AdoptedVulkan {
  VkInstance instance = VK_NULL_HANDLE;
  VkPhysicalDevice physical_device = VK_NULL_HANDLE;
  VkDevice device = VK_NULL_HANDLE;
  VkQueue queue = VK_NULL_HANDLE;
  uint32_t queue_family = 0;
};

struct GpuContextOptions {
  std::string device;  // index or name substring; empty = VKDPS_DEVICE, then type preference
  bool validation = false;
  // Synchronization validation too (implies validation). VKDPS_SYNC_VALIDATION=1
  // turns it on for every context made with validation, so that one variable
  // covers the tests, the CLI and the benchmark alike.
  bool sync_validation = false;
  bool print_messages = true;  // echo validation messages to stderr as they arrive
  vk::LavapipeWorkload lavapipe_workload = vk::LavapipeWorkload::Convolutions;
};

class GpuContext {
 public:
  explicit GpuContext(const GpuContextOptions& options);
  explicit GpuContext(const AdoptedVulkan& adopted);
  ~GpuContext();
  GpuContext(const GpuContext&) = delete;
  GpuContext& operator=(const GpuContext&) = delete;

  vk::Instance& instance() { return *instance_; }
  const vk::Device& device() const { return *device_; }
  vk::MemoryAllocator& allocator() { return *allocator_; }
  vk::PipelineCache& pipelines() { return *pipelines_; }

  // A device-local storage buffer of `bytes` bytes.
  vk::Buffer create_buffer(size_t bytes);
  void upload(const vk::Buffer& buffer, const void* data, size_t bytes, size_t offset = 0);
  void download(const vk::Buffer& buffer, void* data, size_t bytes, size_t offset = 0);

  bool validation_enabled() const { return instance_->validation_enabled(); }
  // Validation messages reported so far (0 when validation is off).
  size_t validation_message_count() const { return instance_->validation_message_count(); }

 private:
  std::unique_ptr<vk::Instance> instance_;
  std::unique_ptr<vk::Device> device_;
  std::unique_ptr<vk::MemoryAllocator> allocator_;
  std::unique_ptr<vk::PipelineCache> pipelines_;
  std::unique_ptr<vk::CommandRecorder> transfer_;
  std::mutex transfer_mutex_;  // upload/download may be called from several threads
};

}  // namespace vkdps
