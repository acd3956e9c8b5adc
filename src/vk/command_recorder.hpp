// Records a sequence of compute dispatches and copies into one command
// buffer and submits it once. Barriers are derived from each buffer's use:
// a dispatch that reads or writes a buffer written since the last barrier
// (or writes one read since then) gets a barrier before it, nothing else does.
//
// Each call checks its arguments and allocates its descriptor set at once, but
// the commands reach the command buffer only at submit() (or end_external()),
// in the order they were recorded: the pipelines a recording binds compile on
// PipelineCache's worker threads meanwhile, and submit() waits for them (and
// throws a compilation's error before anything is submitted).
#pragma once

#include <vulkan/vulkan.h>

#include <cstdint>
#include <functional>
#include <map>
#include <set>
#include <span>
#include <tuple>
#include <type_traits>
#include <vector>

#include "vk/pipeline.hpp"

namespace vkdps::vk {

class Device;

// A range of a buffer bound to one of a shader's bindings. A storage-buffer
// binding leaves texel_format undefined; a uniform-texel-buffer binding names
// the view's format, and its offset and range then follow the texel-buffer
// limits (minTexelBufferOffsetAlignment, maxTexelBufferElements) instead.
struct BufferBinding {
  VkBuffer buffer = VK_NULL_HANDLE;
  VkDeviceSize offset = 0;  // bytes; a multiple of minStorageBufferOffsetAlignment
  VkDeviceSize range = 0;   // bytes; at most maxStorageBufferRange
  bool written = false;     // the shader writes through this binding
  VkFormat texel_format = VK_FORMAT_UNDEFINED;
};

class CommandRecorder {
 public:
  explicit CommandRecorder(const Device& device);
  ~CommandRecorder();
  CommandRecorder(const CommandRecorder&) = delete;
  CommandRecorder& operator=(const CommandRecorder&) = delete;

  // Starts a new recording; the previous one must have completed.
  void begin();
  // Records into the application's command buffer (in the recording state)
  // instead, between a barrier that makes everything before visible to vkdps
  // and one (end_external) that makes vkdps's writes visible to everything
  // after. Descriptor sets and views stay alive until the next begin.
  void begin_external(VkCommandBuffer command_buffer);
  void end_external();
  // Records one dispatch of at least `invocations` invocations in each dimension,
  // in workgroups of the shader's own size (the shader bounds-checks the rest):
  // one vkCmdDispatch, or several vkCmdDispatchBase calls when a workgroup count
  // exceeds maxComputeWorkGroupCount. `push_size` must be the size of the shader's
  // push-constant block.
  void dispatch(const ComputePipeline& pipeline, std::span<const BufferBinding> bindings, const void* push_constants,
                uint32_t push_size, size_t invocations_x, size_t invocations_y, size_t invocations_z);
  // The same with the shader's generated push-constant struct (shaders::<name>::Params).
  template <typename Params>
  void dispatch(const ComputePipeline& pipeline, std::span<const BufferBinding> bindings, const Params& params,
                size_t invocations_x, size_t invocations_y, size_t invocations_z) {
    static_assert(std::is_trivially_copyable_v<Params> && Params::size_bytes <= kPushConstantBytes);
    dispatch(pipeline, bindings, &params, Params::size_bytes, invocations_x, invocations_y, invocations_z);
  }
  void copy(VkBuffer src, VkDeviceSize src_offset, VkBuffer dst, VkDeviceSize dst_offset, VkDeviceSize size);
  // Fills `size` bytes (a multiple of 4) with a 32-bit pattern.
  void fill(VkBuffer buffer, VkDeviceSize offset, VkDeviceSize size, uint32_t pattern);
  // Whole-image copies of mip 0, layer 0, colour aspect, tightly packed.
  void copy_image_to_buffer(VkImage image, VkImageLayout layout, uint32_t width, uint32_t height, VkBuffer buffer,
                            VkDeviceSize offset);
  void copy_buffer_to_image(VkBuffer buffer, VkDeviceSize offset, VkImage image, VkImageLayout layout, uint32_t width,
                            uint32_t height);
  void write_timestamp(VkQueryPool pool, uint32_t query);
  void reset_queries(VkQueryPool pool, uint32_t first, uint32_t count);

  // Ends the current segment of our own recording: the commands since begin()
  // or the previous end_segment() go into a command buffer of their own,
  // submitted by submit() in order with a fence of its own, so that
  // segments_completed() can tell how far the device has got. Barriers keep
  // working across segments (a barrier's scope is every earlier command in
  // submission order). Ignored when recording into the application's buffer.
  void end_segment();
  // Waits for the pipelines this recording binds so far to be created, throwing a
  // compilation's error; records and submits nothing.
  void wait_for_pipelines() const {
    for (const ComputePipeline* pipeline : pipelines_used_) pipeline->handle();
  }
  // Ends recording and submits (each segment in turn); returns at once.
  void submit();
  // Waits for the last submission; throws DeviceLost and friends.
  void wait();
  // Waits at most `timeout_ns` for the last submission: true once it has
  // completed (or nothing is pending), false if it is still running.
  bool wait_for(uint64_t timeout_ns);
  // True when nothing is pending or the last submission has completed.
  bool finished() const;
  // How many of the last submission's segments, in order, have completed.
  size_t segments_completed() const;
  void submit_and_wait() {
    submit();
    wait();
  }

  // `buffer` was written by an earlier submission (e.g. a cache kept across
  // forwards): its first access in this recording comes after a barrier, as
  // if it had been written in it.
  void written_before(VkBuffer buffer) { written_since_barrier_.insert(buffer); }

  uint32_t barrier_count() const { return barrier_count_; }

  // Test only: records no barrier between dispatches and copies, however they
  // use their buffers, so that tests can check synchronization validation sees
  // the hazards (tests/test_sync_validation.cpp). Never set outside tests.
  void skip_barriers_for_testing() { skip_barriers_for_testing_ = true; }

 private:
  void before_access(const std::vector<VkBuffer>& reads, const std::vector<VkBuffer>& writes);
  // Queues a command for the command buffer being recorded.
  void emit(std::function<void(VkCommandBuffer)> command) { commands_.push_back(std::move(command)); }
  // Waits for the recording's pipelines, then records its queued commands into active_.
  void flush();
  void reset_recording_state();
  void barrier();
  VkDescriptorSet allocate_set(VkDescriptorSetLayout layout);
  // A descriptor set of `pipeline`'s layout holding `bindings`, each checked against the shader's
  // binding kinds and the device's limits.
  VkDescriptorSet write_descriptor_set(const ComputePipeline& pipeline, std::span<const BufferBinding> bindings);
  VkBufferView view_of(const BufferBinding& binding);
  void destroy_views();

  const Device& device_;
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkCommandBuffer command_buffer_ = VK_NULL_HANDLE;  // ours
  VkCommandBuffer active_ = VK_NULL_HANDLE;          // being recorded: ours or the application's
  VkFence fence_ = VK_NULL_HANDLE;
  // The segments after the first (whose are command_buffer_ and fence_): made
  // when a recording first needs them, kept for the next ones.
  struct Segment {
    VkCommandBuffer command_buffer = VK_NULL_HANDLE;
    VkFence fence = VK_NULL_HANDLE;
  };
  std::vector<Segment> extra_segments_;
  std::vector<size_t> segment_ends_;       // positions in commands_ where end_segment() was called
  std::vector<VkFence> submitted_fences_;  // of the last submit()'s segments, in order
  // A command buffer of pool_ and a fence; throws as their creation fails.
  Segment make_segment();
  std::vector<VkDescriptorPool> descriptor_pools_;
  // Texel-buffer views of the current recording, shared by dispatches that bind the
  // same range; destroyed once the recording has completed (at the next begin()).
  std::map<std::tuple<VkBuffer, VkDeviceSize, VkDeviceSize, VkFormat>, VkBufferView> views_;
  size_t current_pool_ = 0;
  bool recording_ = false;
  bool pending_ = false;
  std::vector<std::function<void(VkCommandBuffer)>> commands_;
  std::vector<const ComputePipeline*> pipelines_used_;
  std::set<VkBuffer> written_since_barrier_;
  std::set<VkBuffer> read_since_barrier_;
  uint32_t barrier_count_ = 0;
  bool skip_barriers_for_testing_ = false;
};

}  // namespace vkdps::vk
