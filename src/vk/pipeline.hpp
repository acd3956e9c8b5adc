// Compute pipelines. Every vkdps shader binds N buffers at set 0, bindings
// 0..N-1 (storage buffers, or uniform texel buffers where the shader says so),
// and takes one push-constant block of at most 128 bytes; specialization
// constants are 32-bit values with ids 0..K-1. The pipeline reads all of that
// from the shader's SPIR-V (shader_interface.hpp); the host passes the
// constants as the shader's generated Constants struct (cmake/EmbedShaders.cmake).
#pragma once

#include <vulkan/vulkan.h>

#include <array>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <span>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "vk/shader_interface.hpp"

namespace vkdps::vk {

class Device;

// The push-constant range every pipeline layout declares (Vulkan's guaranteed minimum).
inline constexpr uint32_t kPushConstantBytes = 128;

// A shader's SPIR-V, as cmake/EmbedShaders.cmake embeds it (shaders::<name>::code).
struct ShaderCode {
  const char* name;
  const uint32_t* words;
  size_t size_bytes;
};

// A compute pipeline. Its set and pipeline layouts are made at construction;
// the VkPipeline itself (the driver's shader compilation, the slow part) is made
// by compile(), which PipelineCache runs on its worker threads, so that a
// recording can go on while the pipelines it uses compile. handle() waits for
// compile() and rethrows its error.
class ComputePipeline {
 public:
  // `specialization`: the values of the shader's specialization constants, by id.
  ComputePipeline(const Device& device, const ShaderCode& shader, ShaderInterface interface,
                  std::vector<uint32_t> specialization);
  ~ComputePipeline();
  ComputePipeline(const ComputePipeline&) = delete;
  ComputePipeline& operator=(const ComputePipeline&) = delete;

  // Creates the VkPipeline (once); any failure is kept for handle() to throw. `account` is
  // given the creation's seconds before handle() can return, so that whoever waited for the
  // pipeline finds them counted.
  void compile(VkPipelineCache cache, const std::function<void(double)>& account);
  // Marks a pipeline whose compile() will never run (its cache is being destroyed).
  void cancel();
  // The VkPipeline, waiting for compile() if it is still running; throws its error.
  VkPipeline handle() const;
  // True once compile() has ended in an error (the cache then makes the pipeline anew).
  bool failed() const;
  VkPipelineLayout layout() const { return layout_; }
  VkDescriptorSetLayout set_layout() const { return set_layout_; }
  uint32_t binding_count() const { return interface_.binding_count; }
  bool is_texel_binding(uint32_t binding) const { return (interface_.texel_buffer_mask >> binding) & 1u; }
  const std::array<uint32_t, 3>& local_size() const { return interface_.local_size; }
  uint32_t push_constant_bytes() const { return interface_.push_constant_bytes; }
  const std::string& name() const { return name_; }

 private:
  // The VkPipeline, or an exception.
  VkPipeline create(VkPipelineCache cache) const;

  VkDevice device_;
  std::string name_;
  const uint32_t* words_;
  size_t size_bytes_;
  std::vector<uint32_t> specialization_;
  ShaderInterface interface_;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  mutable std::mutex mutex_;
  mutable std::condition_variable compiled_;
  bool done_ = false;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
  std::exception_ptr error_;
};

// Builds each (shader, specialization) pair once and hands out the same
// pipeline afterwards. get() returns at once and queues the compilation for a
// pool of worker threads (one per core, at most kMaxCompileThreads): the driver
// compiles the pipelines of a recording in parallel while the recording goes on,
// and CommandRecorder waits for them only when it emits its commands. A pipeline
// whose compilation failed is made anew by the next get(). Thread-safe.
class PipelineCache {
 public:
  static constexpr unsigned kMaxCompileThreads = 8;

  explicit PipelineCache(const Device& device);
  ~PipelineCache();
  PipelineCache(const PipelineCache&) = delete;
  PipelineCache& operator=(const PipelineCache&) = delete;

  // The pipeline of `Shader`, a generated shaders::<name>, with these values of its
  // specialization constants (the shader's defaults where not given).
  template <typename Shader>
  const ComputePipeline& get(const typename Shader::Constants& constants = {}) {
    const auto values = constants.values();
    return get(Shader::code, std::span<const uint32_t>(values));
  }
  // The same from the SPIR-V and the constants' values by constant_id, which must
  // be as many as the shader declares.
  const ComputePipeline& get(const ShaderCode& shader, std::span<const uint32_t> specialization);
  size_t size() const;
  // Seconds the worker threads spent creating pipelines, summed over threads
  // (reported apart from run time).
  double creation_seconds() const;

 private:
  void work();

  const Device& device_;
  VkPipelineCache cache_ = VK_NULL_HANDLE;
  mutable std::mutex mutex_;
  std::condition_variable queued_;
  std::map<std::string, ShaderInterface> interfaces_;  // by shader name, read once
  std::map<std::pair<std::string, std::vector<uint32_t>>, std::unique_ptr<ComputePipeline>> pipelines_;
  // Failed pipelines replaced by get(): kept until the cache goes, since a
  // recording may still refer to them (its submit then throws their error).
  std::vector<std::unique_ptr<ComputePipeline>> replaced_;
  std::deque<ComputePipeline*> queue_;
  std::vector<std::thread> workers_;
  bool stopping_ = false;
  double creation_seconds_ = 0;
};

}  // namespace vkdps::vk
