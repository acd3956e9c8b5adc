// Compute pipelines. Every vkdps shader binds N buffers at set 0, bindings
// 0..N-1 (storage buffers, or uniform texel buffers where the shader says so),
// and takes one push-constant block of at most 128 bytes; specialization
// constants are 32-bit values with ids 0..K-1.
#pragma once

#include <vulkan/vulkan.h>

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace vkdps::vk {

class Device;

struct ShaderCode {
  const char* name;
  const uint32_t* words;
  size_t size_bytes;
  uint32_t binding_count;
  // Bit i set: binding i is a uniform texel buffer (samplerBuffer), else a storage buffer.
  uint32_t texel_buffer_mask = 0;
};

class ComputePipeline {
 public:
  ComputePipeline(const Device& device, const ShaderCode& shader, const std::vector<uint32_t>& specialization,
                  VkPipelineCache cache);
  ~ComputePipeline();
  ComputePipeline(const ComputePipeline&) = delete;
  ComputePipeline& operator=(const ComputePipeline&) = delete;

  VkPipeline handle() const { return pipeline_; }
  VkPipelineLayout layout() const { return layout_; }
  VkDescriptorSetLayout set_layout() const { return set_layout_; }
  uint32_t binding_count() const { return binding_count_; }
  bool is_texel_binding(uint32_t binding) const { return (texel_buffer_mask_ >> binding) & 1u; }
  const std::string& name() const { return name_; }

 private:
  VkDevice device_;
  std::string name_;
  uint32_t binding_count_;
  uint32_t texel_buffer_mask_;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
};

// Builds each (shader, specialization) pair once and hands out the same
// pipeline afterwards. Thread-safe.
class PipelineCache {
 public:
  explicit PipelineCache(const Device& device);
  ~PipelineCache();
  PipelineCache(const PipelineCache&) = delete;
  PipelineCache& operator=(const PipelineCache&) = delete;

  const ComputePipeline& get(const ShaderCode& shader, const std::vector<uint32_t>& specialization);
  size_t size() const;
  // Total wall time spent creating pipelines, in seconds (reported apart from run time).
  double creation_seconds() const;

 private:
  const Device& device_;
  VkPipelineCache cache_ = VK_NULL_HANDLE;
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, std::vector<uint32_t>>, std::unique_ptr<ComputePipeline>> pipelines_;
  double creation_seconds_ = 0;
};

}  // namespace vkdps::vk
