#include "runtime/gpu_context.hpp"

#include <cstdlib>
#include <cstring>
#include <string>

#include "vkdps/error.hpp"

namespace vkdps {

GpuContext::GpuContext(const GpuContextOptions& options) {
  vk::InstanceOptions instance_options;
  const char* sync = std::getenv("VKDPS_SYNC_VALIDATION");
  const bool sync_from_env = sync != nullptr && std::string(sync) == "1";
  instance_options.sync_validation = options.sync_validation || (options.validation && sync_from_env);
  instance_options.validation = options.validation || instance_options.sync_validation;
  instance_options.print_messages = options.print_messages;
  instance_options.lavapipe_workload = options.lavapipe_workload;
  instance_ = std::make_unique<vk::Instance>(instance_options);
  auto physical = vk::select_physical_device(*instance_, options.device);
  device_ = std::make_unique<vk::Device>(*instance_, physical);
  allocator_ = std::make_unique<vk::MemoryAllocator>(*device_);
  pipelines_ = std::make_unique<vk::PipelineCache>(*device_);
  transfer_ = std::make_unique<vk::CommandRecorder>(*device_);
}

GpuContext::GpuContext(const AdoptedVulkan& adopted) {
  if (adopted.physical_device == VK_NULL_HANDLE)
    throw Error(ErrorCode::InvalidArgument, "an adopted context needs the VkPhysicalDevice its VkDevice was made from");
  instance_ = std::make_unique<vk::Instance>(adopted.instance);
  vk::PhysicalDeviceInfo physical;
  bool found = false;
  for (const auto& d : vk::list_physical_devices(*instance_))
    if (d.handle == adopted.physical_device) {
      physical = d;
      found = true;
    }
  if (!found)
    throw Error(ErrorCode::InvalidArgument, "the adopted VkPhysicalDevice does not belong to the adopted VkInstance");
  device_ = std::make_unique<vk::Device>(physical, adopted.device, adopted.queue, adopted.queue_family);
  allocator_ = std::make_unique<vk::MemoryAllocator>(*device_);
  pipelines_ = std::make_unique<vk::PipelineCache>(*device_);
  transfer_ = std::make_unique<vk::CommandRecorder>(*device_);
}

GpuContext::~GpuContext() {
  // Destroy in dependency order: nothing may outlive the device it came from.
  transfer_.reset();
  pipelines_.reset();
  allocator_.reset();
  device_.reset();
  instance_.reset();
}

vk::Buffer GpuContext::create_buffer(size_t bytes) {
  return vk::Buffer(*device_, *allocator_, bytes, vk::MemoryKind::DeviceLocal);
}

void GpuContext::upload(const vk::Buffer& buffer, const void* data, size_t bytes, size_t offset) {
  if (bytes == 0) return;
  if (buffer.mapped()) {
    std::memcpy(static_cast<char*>(buffer.mapped()) + offset, data, bytes);
    return;
  }
  vk::Buffer staging(*device_, *allocator_, bytes, vk::MemoryKind::HostStaging);
  std::memcpy(staging.mapped(), data, bytes);
  std::lock_guard<std::mutex> lock(transfer_mutex_);
  transfer_->begin();
  transfer_->copy(staging.handle(), 0, buffer.handle(), offset, bytes);
  transfer_->submit_and_wait();
}

void GpuContext::download(const vk::Buffer& buffer, void* data, size_t bytes, size_t offset) {
  if (bytes == 0) return;
  if (buffer.mapped()) {
    std::memcpy(data, static_cast<const char*>(buffer.mapped()) + offset, bytes);
    return;
  }
  vk::Buffer staging(*device_, *allocator_, bytes, vk::MemoryKind::HostStaging);
  std::lock_guard<std::mutex> lock(transfer_mutex_);
  transfer_->begin();
  transfer_->copy(buffer.handle(), offset, staging.handle(), 0, bytes);
  transfer_->submit_and_wait();
  std::memcpy(data, staging.mapped(), bytes);
}

}  // namespace vkdps
