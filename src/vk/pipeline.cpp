#include "vk/pipeline.hpp"

#include <algorithm>
#include <chrono>

#include "vk/check.hpp"
#include "vk/device.hpp"
#include "vk/fault_injection.hpp"
#include "vkdps/error.hpp"

namespace vkdps::vk {

ComputePipeline::ComputePipeline(const Device& device, const ShaderCode& shader, ShaderInterface interface,
                                 std::vector<uint32_t> specialization)
    : device_(device.handle()),
      name_(shader.name),
      words_(shader.words),
      size_bytes_(shader.size_bytes),
      specialization_(std::move(specialization)),
      interface_(std::move(interface)) {
  if (interface_.push_constant_bytes > kPushConstantBytes)
    throw Error(ErrorCode::InvalidArgument,
                "shader " + name_ + " has " + std::to_string(interface_.push_constant_bytes) +
                    " bytes of push constants, more than " + std::to_string(kPushConstantBytes));
  std::vector<VkDescriptorSetLayoutBinding> bindings(binding_count());
  for (uint32_t i = 0; i < binding_count(); ++i) {
    bindings[i].binding = i;
    bindings[i].descriptorType =
        is_texel_binding(i) ? VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    bindings[i].descriptorCount = 1;
    bindings[i].stageFlags = VK_SHADER_STAGE_COMPUTE_BIT;
  }
  VkDescriptorSetLayoutCreateInfo set_info{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  set_info.bindingCount = binding_count();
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
}

VkPipeline ComputePipeline::create(VkPipelineCache cache) const {
  // The host memory first, so that running out of it cannot leak the module.
  std::vector<VkSpecializationMapEntry> entries(specialization_.size());
  for (uint32_t i = 0; i < entries.size(); ++i)
    entries[i] = {i, static_cast<uint32_t>(i * sizeof(uint32_t)), sizeof(uint32_t)};
  const std::string failure = " for shader " + name_;
  VkShaderModuleCreateInfo module_info{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  module_info.codeSize = size_bytes_;
  module_info.pCode = words_;
  VkShaderModule module = VK_NULL_HANDLE;
  VkResult result =
      create_unless_host_fault([&] { return vkCreateShaderModule(device_, &module_info, nullptr, &module); });
  if (result != VK_SUCCESS) throw_vk_error(result, ("vkCreateShaderModule" + failure).c_str());
  VkSpecializationInfo spec{};
  spec.mapEntryCount = static_cast<uint32_t>(entries.size());
  spec.pMapEntries = entries.data();
  spec.dataSize = specialization_.size() * sizeof(uint32_t);
  spec.pData = specialization_.data();

  VkComputePipelineCreateInfo info{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
  // DISPATCH_BASE lets the recorder split a dispatch that exceeds
  // maxComputeWorkGroupCount into several vkCmdDispatchBase calls.
  info.flags = VK_PIPELINE_CREATE_DISPATCH_BASE_BIT;
  info.stage.sType = VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO;
  info.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
  info.stage.module = module;
  info.stage.pName = "main";
  info.stage.pSpecializationInfo = specialization_.empty() ? nullptr : &spec;
  info.layout = layout_;
  VkPipeline pipeline = VK_NULL_HANDLE;
  result =
      create_unless_host_fault([&] { return vkCreateComputePipelines(device_, cache, 1, &info, nullptr, &pipeline); });
  vkDestroyShaderModule(device_, module, nullptr);
  if (result != VK_SUCCESS) throw_vk_error(result, ("vkCreateComputePipelines" + failure).c_str());
  return pipeline;
}

void ComputePipeline::compile(VkPipelineCache cache, const std::function<void(double)>& account) {
  // On a worker thread, where an exception would end the process: every
  // failure, exhausted host memory included, is kept for handle() to rethrow.
  VkPipeline pipeline = VK_NULL_HANDLE;
  std::exception_ptr error;
  const auto start = std::chrono::steady_clock::now();
  try {
    pipeline = create(cache);
  } catch (...) {
    error = std::current_exception();
  }
  account(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    pipeline_ = pipeline;
    error_ = error;
    done_ = true;
  }
  compiled_.notify_all();
}

void ComputePipeline::cancel() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (done_) return;
    error_ = std::make_exception_ptr(Error(
        ErrorCode::InvalidArgument, "pipeline for shader " + name_ + " was not compiled: its cache was destroyed"));
    done_ = true;
  }
  compiled_.notify_all();
}

VkPipeline ComputePipeline::handle() const {
  std::unique_lock<std::mutex> lock(mutex_);
  compiled_.wait(lock, [&] { return done_; });
  if (error_) std::rethrow_exception(error_);
  return pipeline_;
}

bool ComputePipeline::failed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return done_ && error_ != nullptr;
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
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
    for (ComputePipeline* pipeline : queue_) pipeline->cancel();
    queue_.clear();
  }
  queued_.notify_all();
  for (auto& worker : workers_) worker.join();  // each finishes the compile it is running
  pipelines_.clear();
  replaced_.clear();
  vkDestroyPipelineCache(device_.handle(), cache_, nullptr);
}

void PipelineCache::work() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    queued_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
    if (stopping_) return;
    ComputePipeline* pipeline = queue_.front();
    queue_.pop_front();
    lock.unlock();
    pipeline->compile(cache_, [this](double seconds) {
      std::lock_guard<std::mutex> counting(mutex_);
      creation_seconds_ += seconds;
    });
    lock.lock();
  }
}

const ComputePipeline& PipelineCache::get(const ShaderCode& shader, std::span<const uint32_t> values) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto known = interfaces_.find(shader.name);
  if (known == interfaces_.end())
    known = interfaces_.emplace(shader.name, reflect_shader(shader.name, shader.words, shader.size_bytes)).first;
  const size_t declared = known->second.specialization_constants.size();
  if (values.size() != declared)
    throw Error(ErrorCode::InvalidArgument, "shader " + std::string(shader.name) + " has " + std::to_string(declared) +
                                                " specialization constants, " + std::to_string(values.size()) +
                                                " were given");
  std::vector<uint32_t> specialization(values.begin(), values.end());
  auto key = std::make_pair(std::string(shader.name), specialization);
  auto it = pipelines_.find(key);
  if (it != pipelines_.end()) {
    if (!it->second->failed()) return *it->second;
    replaced_.push_back(std::move(it->second));
    pipelines_.erase(it);
  }
  // Workers start with the first pipelines queued, one per pipeline up to the
  // core count; before the pipeline is queued, so that a failure to start one
  // (host memory, threads) cannot leave a queued pipeline no worker compiles.
  const unsigned cores = std::max(1u, std::min(std::thread::hardware_concurrency(), kMaxCompileThreads));
  if (workers_.size() < cores) workers_.emplace_back([this] { work(); });
  auto pipeline = std::make_unique<ComputePipeline>(device_, shader, known->second, specialization);
  ComputePipeline* queued = pipeline.get();
  const auto slot = pipelines_.emplace(key, std::move(pipeline)).first;
  // A pipeline in the map is one that will be compiled: a later get() would
  // hand it out and its handle() wait for it forever.
  try {
    queue_.push_back(queued);
  } catch (...) {
    pipelines_.erase(slot);
    throw;
  }
  queued_.notify_one();
  return *slot->second;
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
