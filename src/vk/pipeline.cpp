#include "vk/pipeline.hpp"

#include <chrono>

#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"

namespace vkdps::vk {

constexpr uint32_t kPushConstantBytes = 128;

ComputePipeline::ComputePipeline(const Device& device, const ShaderCode& shader,
                                 const std::vector<uint32_t>& specialization, VkPipelineCache cache)
    : device_(device.handle()),
      name_(shader.name),
      binding_count_(shader.binding_count),
      texel_buffer_mask_(shader.texel_buffer_mask) {
  std::vector<VkDescriptorSetLayoutBinding> bindings(binding_count_);
  for (uint32_t i = 0; i < binding_count_; ++i) {
    bindings[i].binding = i;
    bindings[i].descriptorType =
        is_texel_binding(i) ? VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    bindings[i].descriptorCount = 1;
    bindings[i].stageFlags = VK_SHADER_STAGE_COMPUTE_BIT;
  }
  VkDescriptorSetLayoutCreateInfo set_info{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  set_info.bindingCount = binding_count_;
  set_info.pBindings = bindings.data();
  check(
      create_unless_host_fault([&] { return vkCreateDescriptorSetLayout(device_, &set_info, nullptr, &set_layout_); }),
      "vkCreateDescriptorSetLayout");

  VkPushConstantRange push{VK_SHADER_STAGE_COMPUTE_BIT, 0, kPushConstantBytes};
  VkPipelineLayoutCreateInfo layout_info{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
  layout_info.setLayoutCount = 1;
  layout_info.pSetLayouts = &set_layout_;
  layout_info.pushConstantRangeCount = 1;
  layout_info.pPushConstantRanges = &push;
  VkResult result =
      create_unless_host_fault([&] { return vkCreatePipelineLayout(device_, &layout_info, nullptr, &layout_); });
  if (result != VK_SUCCESS) {
    vkDestroyDescriptorSetLayout(device_, set_layout_, nullptr);
    throw_vk_error(result, "vkCreatePipelineLayout");
  }

  VkShaderModuleCreateInfo module_info{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  module_info.codeSize = shader.size_bytes;
  module_info.pCode = shader.words;
  VkShaderModule module = VK_NULL_HANDLE;
  result = create_unless_host_fault([&] { return vkCreateShaderModule(device_, &module_info, nullptr, &module); });
  const char* failed = "vkCreateShaderModule";
  if (result == VK_SUCCESS) {
    std::vector<VkSpecializationMapEntry> entries(specialization.size());
    for (uint32_t i = 0; i < entries.size(); ++i)
      entries[i] = {i, static_cast<uint32_t>(i * sizeof(uint32_t)), sizeof(uint32_t)};
    VkSpecializationInfo spec{};
    spec.mapEntryCount = static_cast<uint32_t>(entries.size());
    spec.pMapEntries = entries.data();
    spec.dataSize = specialization.size() * sizeof(uint32_t);
    spec.pData = specialization.data();

    VkComputePipelineCreateInfo info{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    // DISPATCH_BASE lets the recorder split a dispatch that exceeds
    // maxComputeWorkGroupCount into several vkCmdDispatchBase calls.
    info.flags = VK_PIPELINE_CREATE_DISPATCH_BASE_BIT;
    info.stage.sType = VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO;
    info.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
    info.stage.module = module;
    info.stage.pName = "main";
    info.stage.pSpecializationInfo = specialization.empty() ? nullptr : &spec;
    info.layout = layout_;
    result = create_unless_host_fault(
        [&] { return vkCreateComputePipelines(device_, cache, 1, &info, nullptr, &pipeline_); });
    failed = "vkCreateComputePipelines";
    vkDestroyShaderModule(device_, module, nullptr);
  }
  if (result != VK_SUCCESS) {
    vkDestroyPipelineLayout(device_, layout_, nullptr);
    vkDestroyDescriptorSetLayout(device_, set_layout_, nullptr);
    throw_vk_error(result, (std::string(failed) + " for shader " + name_).c_str());
  }
}

ComputePipeline::~ComputePipeline() {
  vkDestroyPipeline(device_, pipeline_, nullptr);
  vkDestroyPipelineLayout(device_, layout_, nullptr);
  vkDestroyDescriptorSetLayout(device_, set_layout_, nullptr);
}

PipelineCache::PipelineCache(const Device& device) : device_(device) {
  VkPipelineCacheCreateInfo info{VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO};
  check(create_unless_host_fault([&] { return vkCreatePipelineCache(device_.handle(), &info, nullptr, &cache_); }),
        "vkCreatePipelineCache");
}

PipelineCache::~PipelineCache() {
  pipelines_.clear();
  vkDestroyPipelineCache(device_.handle(), cache_, nullptr);
}

const ComputePipeline& PipelineCache::get(const ShaderCode& shader, const std::vector<uint32_t>& specialization) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto key = std::make_pair(std::string(shader.name), specialization);
  auto it = pipelines_.find(key);
  if (it != pipelines_.end()) return *it->second;
  auto start = std::chrono::steady_clock::now();
  auto pipeline = std::make_unique<ComputePipeline>(device_, shader, specialization, cache_);
  creation_seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return *pipelines_.emplace(key, std::move(pipeline)).first->second;
}

size_t PipelineCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return pipelines_.size();
}

double PipelineCache::creation_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return creation_seconds_;
}

}  // namespace vkdps::vk
