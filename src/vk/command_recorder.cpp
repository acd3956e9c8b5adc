#include "vk/command_recorder.hpp"

#include <algorithm>
#include <array>
#include <cstring>
#include <string>

#include "vk/buffer.hpp"
#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"
#include "vk/pipeline.hpp"

namespace vkdps::vk {
namespace {

constexpr uint32_t kSetsPerPool = 512;
constexpr uint32_t kMaxBindingsPerSet = 8;

VkDeviceSize texel_bytes(VkFormat format) {
  switch (format) {
    case VK_FORMAT_R32_SFLOAT:
      return 4;
    case VK_FORMAT_R32G32B32A32_SFLOAT:
      return 16;
    default:
      throw Error(ErrorCode::InvalidArgument, "unsupported texel-buffer format");
  }
}

// Throws InvalidArgument where the bindings or the push constants are not as many as the
// shader takes.
void check_dispatch_interface(const ComputePipeline& pipeline, size_t binding_count, uint32_t push_size) {
  if (binding_count != pipeline.binding_count())
    throw Error(ErrorCode::InvalidArgument, "shader " + pipeline.name() + " takes " +
                                                std::to_string(pipeline.binding_count()) + " buffers, " +
                                                std::to_string(binding_count) + " were bound");
  if (push_size != pipeline.push_constant_bytes())
    throw Error(ErrorCode::InvalidArgument,
                "shader " + pipeline.name() + " takes " + std::to_string(pipeline.push_constant_bytes()) +
                    " bytes of push constants, " + std::to_string(push_size) + " were given");
}

// Workgroups of the shader's size along each dimension for at least `invocations`; throws
// LimitExceeded where a count does not fit 32 bits.
std::array<uint32_t, 3> workgroup_counts(const ComputePipeline& pipeline, const std::array<size_t, 3>& invocations) {
  const auto& local_size = pipeline.local_size();
  std::array<uint32_t, 3> groups{};
  for (int d = 0; d < 3; ++d) {
    const size_t count = (invocations[d] + local_size[d] - 1) / local_size[d];
    if (count > UINT32_MAX)
      throw Error(ErrorCode::LimitExceeded, "shader " + pipeline.name() + ": " + std::to_string(invocations[d]) +
                                                " invocations are more than 2^32 workgroups");
    groups[d] = static_cast<uint32_t>(count);
  }
  return groups;
}

// Throws where uniform-texel-buffer binding `what` breaks the device's texel-buffer limits.
void check_texel_binding(const BufferBinding& b, const VkPhysicalDeviceLimits& limits, const std::string& what) {
  const VkDeviceSize texel_size = texel_bytes(b.texel_format);
  if (b.range % texel_size != 0 || b.range / texel_size > limits.maxTexelBufferElements)
    throw Error(ErrorCode::LimitExceeded,
                what + " spans " + std::to_string(b.range) + " bytes, not a whole number of at most " +
                    std::to_string(limits.maxTexelBufferElements) + " texels (maxTexelBufferElements)");
  if (b.offset % limits.minTexelBufferOffsetAlignment != 0)
    throw Error(ErrorCode::InvalidArgument, what + " offset is not aligned to minTexelBufferOffsetAlignment");
}

// Throws where storage-buffer binding `what` breaks the device's storage-buffer limits.
void check_storage_binding(const BufferBinding& b, const VkPhysicalDeviceLimits& limits, const std::string& what) {
  if (b.range > limits.maxStorageBufferRange)
    throw Error(ErrorCode::LimitExceeded, what + " spans " + std::to_string(b.range) +
                                              " bytes, above the device's maxStorageBufferRange of " +
                                              std::to_string(limits.maxStorageBufferRange));
  if (b.offset % limits.minStorageBufferOffsetAlignment != 0)
    throw Error(ErrorCode::InvalidArgument, what + " offset is not aligned to minStorageBufferOffsetAlignment");
}

// Records `groups` workgroups, in vkCmdDispatchBase calls of at most `max` per dimension where
// a count exceeds it.
void cmd_dispatch_groups(VkCommandBuffer cb, const std::array<uint32_t, 3>& groups,
                         const std::array<uint32_t, 3>& max) {
  for (uint32_t z = 0; z < groups[2]; z += max[2])
    for (uint32_t y = 0; y < groups[1]; y += max[1])
      for (uint32_t x = 0; x < groups[0]; x += max[0]) {
        const uint32_t count_x = std::min(max[0], groups[0] - x), count_y = std::min(max[1], groups[1] - y),
                       count_z = std::min(max[2], groups[2] - z);
        // vkCmdDispatch where the base is 0 (every dispatch within the limits):
        // the same work, and the Khronos layer's synchronization validation
        // (1.3.239, Debian 12) checks vkCmdDispatch but not vkCmdDispatchBase,
        // so only this way does VKDPS_SYNC_VALIDATION see the dispatches.
        if (x == 0 && y == 0 && z == 0)
          vkCmdDispatch(cb, count_x, count_y, count_z);
        else
          vkCmdDispatchBase(cb, x, y, z, count_x, count_y, count_z);
      }
}

}  // namespace

CommandRecorder::CommandRecorder(const Device& device) : device_(device) {
  VkCommandPoolCreateInfo pool_info{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pool_info.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pool_info.queueFamilyIndex = device.queue_family();
  check(create_unless_host_fault([&] { return vkCreateCommandPool(device.handle(), &pool_info, nullptr, &pool_); }),
        "vkCreateCommandPool");
  try {
    const Segment first = make_segment();
    command_buffer_ = first.command_buffer;
    fence_ = first.fence;
  } catch (...) {
    vkDestroyCommandPool(device.handle(), pool_, nullptr);
    throw;
  }
}

CommandRecorder::~CommandRecorder() {
  if (pending_)
    vkWaitForFences(device_.handle(), static_cast<uint32_t>(submitted_fences_.size()), submitted_fences_.data(),
                    VK_TRUE, UINT64_MAX);
  destroy_views();
  for (auto pool : descriptor_pools_) vkDestroyDescriptorPool(device_.handle(), pool, nullptr);
  vkDestroyFence(device_.handle(), fence_, nullptr);
  for (const Segment& s : extra_segments_) vkDestroyFence(device_.handle(), s.fence, nullptr);
  vkDestroyCommandPool(device_.handle(), pool_, nullptr);
}

void CommandRecorder::begin() {
  if (pending_) wait();
  check(vkResetCommandBuffer(command_buffer_, 0), "vkResetCommandBuffer");
  destroy_views();
  for (auto pool : descriptor_pools_) vkResetDescriptorPool(device_.handle(), pool, 0);
  current_pool_ = 0;
  VkCommandBufferBeginInfo info{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  info.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  check(vkBeginCommandBuffer(command_buffer_, &info), "vkBeginCommandBuffer");
  active_ = command_buffer_;
  reset_recording_state();
}

CommandRecorder::Segment CommandRecorder::make_segment() {
  VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  alloc.commandPool = pool_;
  alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  alloc.commandBufferCount = 1;
  Segment s;
  check(create_unless_host_fault([&] { return vkAllocateCommandBuffers(device_.handle(), &alloc, &s.command_buffer); }),
        "vkAllocateCommandBuffers");
  VkFenceCreateInfo fence_info{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  const VkResult result =
      create_unless_host_fault([&] { return vkCreateFence(device_.handle(), &fence_info, nullptr, &s.fence); });
  if (result != VK_SUCCESS) {
    vkFreeCommandBuffers(device_.handle(), pool_, 1, &s.command_buffer);
    throw_vk_error(result, "vkCreateFence");
  }
  return s;
}

void CommandRecorder::end_segment() {
  if (!recording_ || active_ != command_buffer_) return;
  if (!segment_ends_.empty() && segment_ends_.back() == commands_.size()) return;  // nothing since the last
  segment_ends_.push_back(commands_.size());
}

void CommandRecorder::reset_recording_state() {
  segment_ends_.clear();
  commands_.clear();
  pipelines_used_.clear();
  written_since_barrier_.clear();
  read_since_barrier_.clear();
  barrier_count_ = 0;
  recording_ = true;
}

void CommandRecorder::flush() {
  try {
    for (const ComputePipeline* pipeline : pipelines_used_) pipeline->handle();  // waits; throws a failure
    for (const auto& command : commands_) command(active_);
  } catch (...) {
    commands_.clear();
    pipelines_used_.clear();
    recording_ = false;
    throw;
  }
  commands_.clear();
  pipelines_used_.clear();
}

void CommandRecorder::begin_external(VkCommandBuffer command_buffer) {
  if (pending_) wait();
  destroy_views();
  for (auto pool : descriptor_pools_) vkResetDescriptorPool(device_.handle(), pool, 0);
  current_pool_ = 0;
  active_ = command_buffer;
  reset_recording_state();
  // Whatever the application recorded or submitted before (e.g. writing the
  // input images) completes and is visible before vkdps reads it.
  VkMemoryBarrier memory{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  memory.srcAccessMask = VK_ACCESS_MEMORY_WRITE_BIT;
  memory.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_READ_BIT |
                         VK_ACCESS_TRANSFER_WRITE_BIT;
  emit([memory](VkCommandBuffer cb) {
    vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT,
                         VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 1, &memory, 0,
                         nullptr, 0, nullptr);
  });
}

void CommandRecorder::end_external() {
  if (!recording_ || active_ == command_buffer_)
    throw Error(ErrorCode::InvalidArgument, "end_external() without begin_external()");
  // vkdps's writes (the output buffer or image) complete and are visible to
  // every later command and to the host once the application's submission is done.
  VkMemoryBarrier memory{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  memory.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  memory.dstAccessMask = VK_ACCESS_MEMORY_READ_BIT | VK_ACCESS_MEMORY_WRITE_BIT | VK_ACCESS_HOST_READ_BIT;
  emit([memory](VkCommandBuffer cb) {
    vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                         VK_PIPELINE_STAGE_ALL_COMMANDS_BIT | VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &memory, 0, nullptr, 0,
                         nullptr);
  });
  flush();
  recording_ = false;
}

void CommandRecorder::copy_image_to_buffer(VkImage image, VkImageLayout layout, uint32_t width, uint32_t height,
                                           VkBuffer buffer, VkDeviceSize offset) {
  before_access({}, {buffer});
  VkBufferImageCopy region{};
  region.bufferOffset = offset;
  region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
  region.imageExtent = {width, height, 1};
  emit([=](VkCommandBuffer cb) { vkCmdCopyImageToBuffer(cb, image, layout, buffer, 1, &region); });
}

void CommandRecorder::copy_buffer_to_image(VkBuffer buffer, VkDeviceSize offset, VkImage image, VkImageLayout layout,
                                           uint32_t width, uint32_t height) {
  before_access({buffer}, {});
  VkBufferImageCopy region{};
  region.bufferOffset = offset;
  region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
  region.imageExtent = {width, height, 1};
  emit([=](VkCommandBuffer cb) { vkCmdCopyBufferToImage(cb, buffer, image, layout, 1, &region); });
}

VkDescriptorSet CommandRecorder::allocate_set(VkDescriptorSetLayout layout) {
  while (true) {
    if (current_pool_ == descriptor_pools_.size()) {
      const VkDescriptorPoolSize sizes[] = {
          {VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, kSetsPerPool * kMaxBindingsPerSet},
          {VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER, kSetsPerPool * kMaxBindingsPerSet}};
      VkDescriptorPoolCreateInfo info{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
      info.maxSets = kSetsPerPool;
      info.poolSizeCount = 2;
      info.pPoolSizes = sizes;
      // Room for the pool first, so that exhausted host memory cannot leak it.
      descriptor_pools_.reserve(descriptor_pools_.size() + 1);
      VkDescriptorPool pool;
      check(create_unless_host_fault([&] { return vkCreateDescriptorPool(device_.handle(), &info, nullptr, &pool); }),
            "vkCreateDescriptorPool");
      descriptor_pools_.push_back(pool);
    }
    VkDescriptorSetAllocateInfo info{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    info.descriptorPool = descriptor_pools_[current_pool_];
    info.descriptorSetCount = 1;
    info.pSetLayouts = &layout;
    VkDescriptorSet set;
    VkResult result = create_unless_host_fault([&] { return vkAllocateDescriptorSets(device_.handle(), &info, &set); });
    if (result == VK_SUCCESS) return set;
    if (result != VK_ERROR_OUT_OF_POOL_MEMORY && result != VK_ERROR_FRAGMENTED_POOL)
      throw_vk_error(result, "vkAllocateDescriptorSets");
    ++current_pool_;
  }
}

VkBufferView CommandRecorder::view_of(const BufferBinding& b) {
  auto key = std::make_tuple(b.buffer, b.offset, b.range, b.texel_format);
  auto it = views_.find(key);
  if (it != views_.end()) return it->second;
  VkBufferViewCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_VIEW_CREATE_INFO};
  info.buffer = b.buffer;
  info.format = b.texel_format;
  info.offset = b.offset;
  info.range = b.range;
  // One lavapipe variant key for every range (vk/buffer.hpp): bits 8-15 never zero. The
  // texels past the span are never read.
  if ((info.range >> 8 & 0xff) == 0 &&
      (info.range + kTexelViewSlack) / texel_bytes(b.texel_format) <= device_.limits().maxTexelBufferElements)
    info.range += kTexelViewSlack;
  // The entry first, so that exhausted host memory cannot leak the view.
  it = views_.emplace(key, VK_NULL_HANDLE).first;
  VkBufferView view = VK_NULL_HANDLE;
  const VkResult result =
      create_unless_host_fault([&] { return vkCreateBufferView(device_.handle(), &info, nullptr, &view); });
  if (result != VK_SUCCESS) {
    views_.erase(it);
    throw_vk_error(result, "vkCreateBufferView");
  }
  it->second = view;
  return view;
}

void CommandRecorder::destroy_views() {
  for (const auto& [key, view] : views_) vkDestroyBufferView(device_.handle(), view, nullptr);
  views_.clear();
}

void CommandRecorder::barrier() {
  VkMemoryBarrier memory{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  memory.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  // SHADER_WRITE / TRANSFER_WRITE in the destination too: a later write to the
  // same buffer must not overtake the earlier one (write-after-write).
  memory.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_READ_BIT |
                         VK_ACCESS_TRANSFER_WRITE_BIT;
  emit([memory](VkCommandBuffer cb) {
    const VkPipelineStageFlags stages = VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT;
    vkCmdPipelineBarrier(cb, stages, stages, 0, 1, &memory, 0, nullptr, 0, nullptr);
  });
  written_since_barrier_.clear();
  read_since_barrier_.clear();
  ++barrier_count_;
}

void CommandRecorder::before_access(const std::vector<VkBuffer>& reads, const std::vector<VkBuffer>& writes) {
  bool hazard = false;
  for (VkBuffer b : reads) hazard |= written_since_barrier_.count(b) > 0;
  for (VkBuffer b : writes) hazard |= written_since_barrier_.count(b) > 0 || read_since_barrier_.count(b) > 0;
  if (hazard && !skip_barriers_for_testing_) barrier();
  read_since_barrier_.insert(reads.begin(), reads.end());
  written_since_barrier_.insert(writes.begin(), writes.end());
}

void CommandRecorder::dispatch(const ComputePipeline& pipeline, std::span<const BufferBinding> bindings,
                               const void* push_constants, uint32_t push_size, size_t invocations_x,
                               size_t invocations_y, size_t invocations_z) {
  if (!recording_) throw Error(ErrorCode::InvalidArgument, "dispatch outside begin()/submit()");
  check_dispatch_interface(pipeline, bindings.size(), push_size);
  const std::array<uint32_t, 3> groups = workgroup_counts(pipeline, {invocations_x, invocations_y, invocations_z});
  if (groups[0] == 0 || groups[1] == 0 || groups[2] == 0) return;
  const VkDescriptorSet set = write_descriptor_set(pipeline, bindings);
  std::vector<VkBuffer> reads, written;
  for (const BufferBinding& b : bindings) (b.written ? written : reads).push_back(b.buffer);
  before_access(reads, written);
  std::array<uint8_t, kPushConstantBytes> push{};
  if (push_size > 0) std::memcpy(push.data(), push_constants, push_size);
  const auto& max_groups = device_.limits().maxComputeWorkGroupCount;
  const std::array<uint32_t, 3> max = {max_groups[0], max_groups[1], max_groups[2]};
  pipelines_used_.push_back(&pipeline);
  const ComputePipeline* bound = &pipeline;
  emit([=](VkCommandBuffer cb) {
    vkCmdBindPipeline(cb, VK_PIPELINE_BIND_POINT_COMPUTE, bound->handle());
    vkCmdBindDescriptorSets(cb, VK_PIPELINE_BIND_POINT_COMPUTE, bound->layout(), 0, 1, &set, 0, nullptr);
    if (push_size > 0) vkCmdPushConstants(cb, bound->layout(), VK_SHADER_STAGE_COMPUTE_BIT, 0, push_size, push.data());
    cmd_dispatch_groups(cb, groups, max);
  });
}

VkDescriptorSet CommandRecorder::write_descriptor_set(const ComputePipeline& pipeline,
                                                      std::span<const BufferBinding> bindings) {
  const auto& limits = device_.limits();
  std::vector<VkDescriptorBufferInfo> infos(bindings.size());
  std::vector<VkWriteDescriptorSet> writes(bindings.size());
  VkDescriptorSet set = allocate_set(pipeline.set_layout());
  std::vector<VkBufferView> views(bindings.size(), VK_NULL_HANDLE);
  for (size_t i = 0; i < bindings.size(); ++i) {
    const auto& b = bindings[i];
    const std::string what = "shader " + pipeline.name() + " binding " + std::to_string(i);
    const bool texel = pipeline.is_texel_binding(static_cast<uint32_t>(i));
    if (texel != (b.texel_format != VK_FORMAT_UNDEFINED))
      throw Error(ErrorCode::InvalidArgument,
                  what + (texel ? " is a texel buffer but was bound without a format"
                                : " is a storage buffer but was bound with a texel format"));
    writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    writes[i].dstSet = set;
    writes[i].dstBinding = static_cast<uint32_t>(i);
    writes[i].descriptorCount = 1;
    if (texel) {
      check_texel_binding(b, limits, what);
      views[i] = view_of(b);
      writes[i].descriptorType = VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER;
      writes[i].pTexelBufferView = &views[i];
    } else {
      check_storage_binding(b, limits, what);
      infos[i] = {b.buffer, b.offset, b.range};
      writes[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
      writes[i].pBufferInfo = &infos[i];
    }
  }
  vkUpdateDescriptorSets(device_.handle(), static_cast<uint32_t>(writes.size()), writes.data(), 0, nullptr);
  return set;
}

void CommandRecorder::copy(VkBuffer src, VkDeviceSize src_offset, VkBuffer dst, VkDeviceSize dst_offset,
                           VkDeviceSize size) {
  before_access({src}, {dst});
  const VkBufferCopy region{src_offset, dst_offset, size};
  emit([=](VkCommandBuffer cb) { vkCmdCopyBuffer(cb, src, dst, 1, &region); });
}

void CommandRecorder::fill(VkBuffer buffer, VkDeviceSize offset, VkDeviceSize size, uint32_t pattern) {
  before_access({}, {buffer});
  emit([=](VkCommandBuffer cb) { vkCmdFillBuffer(cb, buffer, offset, size, pattern); });
}

void CommandRecorder::write_timestamp(VkQueryPool pool, uint32_t query) {
  emit([=](VkCommandBuffer cb) { vkCmdWriteTimestamp(cb, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, pool, query); });
}

void CommandRecorder::reset_queries(VkQueryPool pool, uint32_t first, uint32_t count) {
  emit([=](VkCommandBuffer cb) { vkCmdResetQueryPool(cb, pool, first, count); });
}

void CommandRecorder::submit() {
  if (!recording_ || active_ != command_buffer_) throw Error(ErrorCode::InvalidArgument, "submit() without begin()");
  // Make every device write visible to the host once the fence signals.
  VkMemoryBarrier memory{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  memory.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  memory.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
  emit([memory](VkCommandBuffer cb) {
    vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                         VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &memory, 0, nullptr, 0, nullptr);
  });
  // Segment k holds commands_[ends[k - 1], ends[k]); the first is command_buffer_, begun by begin().
  std::vector<size_t> ends = segment_ends_;
  if (ends.empty() || ends.back() != commands_.size()) ends.push_back(commands_.size());
  while (extra_segments_.size() + 1 < ends.size()) extra_segments_.push_back(make_segment());
  std::vector<VkCommandBuffer> buffers = {command_buffer_};
  for (size_t k = 1; k < ends.size(); ++k) buffers.push_back(extra_segments_[k - 1].command_buffer);
  std::vector<std::function<void(VkCommandBuffer)>> commands = std::move(commands_);
  commands_.clear();
  for (size_t k = 0, start = 0; k < ends.size(); start = ends[k++]) {
    if (k > 0) {
      VkCommandBufferBeginInfo info{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
      info.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
      check(vkBeginCommandBuffer(buffers[k], &info), "vkBeginCommandBuffer");
    }
    active_ = buffers[k];
    commands_.assign(commands.begin() + start, commands.begin() + ends[k]);
    flush();  // waits for the pipelines once, at the first segment
    check(vkEndCommandBuffer(buffers[k]), "vkEndCommandBuffer");
  }
  active_ = command_buffer_;
  recording_ = false;
  submitted_fences_.clear();
  submitted_fences_.reserve(ends.size());  // nothing below allocates on the host
  try {
    for (size_t k = 0; k < ends.size(); ++k) {
      const VkFence fence = k == 0 ? fence_ : extra_segments_[k - 1].fence;
      check(vkResetFences(device_.handle(), 1, &fence), "vkResetFences");
      VkSubmitInfo info{VK_STRUCTURE_TYPE_SUBMIT_INFO};
      info.commandBufferCount = 1;
      info.pCommandBuffers = &buffers[k];
      device_.submit(info, fence);
      submitted_fences_.push_back(fence);
      pending_ = true;
    }
  } catch (...) {
    // The segments already submitted use the caller's buffers, which the
    // caller frees once the error reaches it: they complete first.
    if (pending_)
      vkWaitForFences(device_.handle(), static_cast<uint32_t>(submitted_fences_.size()), submitted_fences_.data(),
                      VK_TRUE, UINT64_MAX);
    pending_ = false;
    throw;
  }
}

bool CommandRecorder::finished() const { return !pending_ || segments_completed() == submitted_fences_.size(); }

size_t CommandRecorder::segments_completed() const {
  size_t k = 0;
  while (k < submitted_fences_.size() && vkGetFenceStatus(device_.handle(), submitted_fences_[k]) == VK_SUCCESS) ++k;
  return k;
}

void CommandRecorder::wait() { wait_for(UINT64_MAX); }

bool CommandRecorder::wait_for(uint64_t timeout_ns) {
  if (!pending_) return true;
  VkResult result = vkWaitForFences(device_.handle(), static_cast<uint32_t>(submitted_fences_.size()),
                                    submitted_fences_.data(), VK_TRUE, timeout_ns);
  if (result == VK_TIMEOUT) return false;
  pending_ = false;
  if (result == VK_SUCCESS && fault_fires(Fault::DeviceLost)) result = VK_ERROR_DEVICE_LOST;
  check(result, "vkWaitForFences");
  return true;
}

}  // namespace vkdps::vk
