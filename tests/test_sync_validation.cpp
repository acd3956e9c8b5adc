// Checks that synchronization validation is really on when the suite asks for
// it (VKDPS_SYNC_VALIDATION=1 / GpuContextOptions::sync_validation), that it
// sees the hazards a missing barrier causes, and that the command recorder's
// own barriers leave it silent. Each test makes a context of its own with
// validation and synchronization validation on, whatever the environment says.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include "runtime/gpu_context.hpp"
#include "shaders/copy_strided.hpp"
#include "vk/check.hpp"

namespace vkdps {
namespace {

// copy_strided's push constants: dst[dst_base + i] = src[src_base + i], i < count.
struct CopyPush {
  uint32_t src_base, dst_base, count, src_stride, dst_stride;
};

constexpr uint32_t kCount = 256;

class SyncValidation : public ::testing::Test {
 protected:
  void SetUp() override {
    GpuContextOptions options;
    options.validation = true;
    options.sync_validation = true;
    // The hazards these tests provoke are expected; each test checks the
    // messages itself, and CTest fails any test that prints a layer message.
    options.print_messages = false;
    gpu_ = std::make_unique<GpuContext>(options);
    for (auto* buffer : {&a_, &b_, &c_}) *buffer = gpu_->create_buffer(kCount * 4);
    const std::vector<float> ones(kCount, 1.0f);
    gpu_->upload(a_, ones.data(), ones.size() * 4);
    gpu_->upload(b_, ones.data(), ones.size() * 4);
    gpu_->upload(c_, ones.data(), ones.size() * 4);
    before_ = gpu_->instance().validation_messages().size();
  }

  // The messages reported since SetUp that name a synchronization hazard.
  std::vector<std::string> hazards() const {
    std::vector<std::string> found;
    const auto messages = gpu_->instance().validation_messages();
    for (size_t i = before_; i < messages.size(); ++i)
      if (messages[i].find("SYNC-HAZARD") != std::string::npos) found.push_back(messages[i]);
    return found;
  }
  size_t new_messages() const { return gpu_->instance().validation_messages().size() - before_; }

  // Records, with the raw Vulkan calls and no barrier between them, copy a -> b
  // then copy b -> c (a read after write of b), and submits them.
  void record_unsynchronized_dispatches() {
    const VkDevice device = gpu_->device().handle();
    const vk::ComputePipeline& pipeline = gpu_->pipelines().get<shaders::copy_strided>();

    VkDescriptorPoolSize size{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, 4};
    VkDescriptorPoolCreateInfo pool_info{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
    pool_info.maxSets = 2;
    pool_info.poolSizeCount = 1;
    pool_info.pPoolSizes = &size;
    VkDescriptorPool descriptor_pool;
    vk::check(vkCreateDescriptorPool(device, &pool_info, nullptr, &descriptor_pool), "vkCreateDescriptorPool");
    const VkDescriptorSetLayout layouts[] = {pipeline.set_layout(), pipeline.set_layout()};
    VkDescriptorSetAllocateInfo set_info{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    set_info.descriptorPool = descriptor_pool;
    set_info.descriptorSetCount = 2;
    set_info.pSetLayouts = layouts;
    VkDescriptorSet sets[2];
    vk::check(vkAllocateDescriptorSets(device, &set_info, sets), "vkAllocateDescriptorSets");
    const VkDescriptorBufferInfo infos[2][2] = {{{a_.handle(), 0, kCount * 4}, {b_.handle(), 0, kCount * 4}},
                                                {{b_.handle(), 0, kCount * 4}, {c_.handle(), 0, kCount * 4}}};
    VkWriteDescriptorSet writes[4];
    for (int s = 0; s < 2; ++s)
      for (int binding = 0; binding < 2; ++binding) {
        VkWriteDescriptorSet& w = writes[s * 2 + binding];
        w = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
        w.dstSet = sets[s];
        w.dstBinding = static_cast<uint32_t>(binding);
        w.descriptorCount = 1;
        w.descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
        w.pBufferInfo = &infos[s][binding];
      }
    vkUpdateDescriptorSets(device, 4, writes, 0, nullptr);

    VkCommandPoolCreateInfo command_pool_info{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    command_pool_info.queueFamilyIndex = gpu_->device().queue_family();
    VkCommandPool command_pool;
    vk::check(vkCreateCommandPool(device, &command_pool_info, nullptr, &command_pool), "vkCreateCommandPool");
    VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    alloc.commandPool = command_pool;
    alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    alloc.commandBufferCount = 1;
    VkCommandBuffer cmd;
    vk::check(vkAllocateCommandBuffers(device, &alloc, &cmd), "vkAllocateCommandBuffers");
    VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
    vk::check(vkBeginCommandBuffer(cmd, &begin), "vkBeginCommandBuffer");
    const CopyPush push{0, 0, kCount, 0, 0};
    vkCmdBindPipeline(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, pipeline.handle());
    vkCmdPushConstants(cmd, pipeline.layout(), VK_SHADER_STAGE_COMPUTE_BIT, 0, sizeof(push), &push);
    for (VkDescriptorSet set : sets) {
      vkCmdBindDescriptorSets(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, pipeline.layout(), 0, 1, &set, 0, nullptr);
      vkCmdDispatch(cmd, kCount / pipeline.local_size()[0], 1, 1);
    }
    vk::check(vkEndCommandBuffer(cmd), "vkEndCommandBuffer");
    VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
    submit.commandBufferCount = 1;
    submit.pCommandBuffers = &cmd;
    gpu_->device().submit(submit, VK_NULL_HANDLE);
    vk::check(vkQueueWaitIdle(gpu_->device().queue()), "vkQueueWaitIdle");
    vkDestroyCommandPool(device, command_pool, nullptr);
    vkDestroyDescriptorPool(device, descriptor_pool, nullptr);
  }

  // Copy a -> b, then b -> c, through `recorder`, submitted and waited for.
  void record_through(vk::CommandRecorder& recorder) {
    const vk::ComputePipeline& pipeline = gpu_->pipelines().get<shaders::copy_strided>();
    const CopyPush push{0, 0, kCount, 0, 0};
    const vk::BufferBinding first[] = {{a_.handle(), 0, kCount * 4, false}, {b_.handle(), 0, kCount * 4, true}};
    const vk::BufferBinding second[] = {{b_.handle(), 0, kCount * 4, false}, {c_.handle(), 0, kCount * 4, true}};
    recorder.begin();
    recorder.dispatch(pipeline, first, &push, sizeof(push), kCount, 1, 1);
    recorder.dispatch(pipeline, second, &push, sizeof(push), kCount, 1, 1);
    recorder.submit_and_wait();
  }

  std::unique_ptr<GpuContext> gpu_;
  vk::Buffer a_, b_, c_;
  size_t before_ = 0;
};

std::string joined(const std::vector<std::string>& lines) {
  std::string text;
  for (const auto& line : lines) text += line + "\n";
  return text;
}

// Shows an expected hazard from its identifier on, without the layer's
// "Validation Error" prefix that CTest treats as a failure.
void show_expected(const std::vector<std::string>& hazards) {
  for (const auto& hazard : hazards) std::printf("[expected] %s\n", hazard.substr(hazard.find("SYNC-HAZARD")).c_str());
}

// Without a barrier, the second dispatch reads b while the first may still be
// writing it: the layer must say so.
TEST_F(SyncValidation, ReportsReadAfterWriteBetweenDispatches) {
  record_unsynchronized_dispatches();
  const auto found = hazards();
  show_expected(found);
  ASSERT_FALSE(found.empty()) << "synchronization validation reported no hazard for two dispatches "
                                 "writing then reading one buffer without a barrier";
  EXPECT_NE(joined(found).find("SYNC-HAZARD-READ-AFTER-WRITE"), std::string::npos) << joined(found);
}

// The command recorder's own calls with its barriers switched off: the layer
// must see them too, or a missing barrier in the recorder would go unnoticed.
// (The recorder issues vkCmdDispatch, not vkCmdDispatchBase, for exactly this
// reason: this layer version does not check vkCmdDispatchBase.)
TEST_F(SyncValidation, ReportsTheCommandRecorderWithoutBarriers) {
  vk::CommandRecorder recorder(gpu_->device());
  recorder.skip_barriers_for_testing();
  record_through(recorder);
  EXPECT_EQ(recorder.barrier_count(), 0u);
  const auto found = hazards();
  show_expected(found);
  ASSERT_FALSE(found.empty()) << "synchronization validation reported no hazard for the command recorder's "
                                 "dispatches without barriers";
  EXPECT_NE(joined(found).find("SYNC-HAZARD-READ-AFTER-WRITE"), std::string::npos) << joined(found);
}

// The same two copies through the command recorder, which puts a barrier
// between them: not a single message.
TEST_F(SyncValidation, CommandRecorderBarrierLeavesItSilent) {
  vk::CommandRecorder recorder(gpu_->device());
  record_through(recorder);
  EXPECT_EQ(recorder.barrier_count(), 1u);
  EXPECT_EQ(new_messages(), 0u) << joined(gpu_->instance().validation_messages());
}

}  // namespace
}  // namespace vkdps
