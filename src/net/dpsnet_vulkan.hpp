// DPSNet's forward on Vulkan: recorded into one command buffer, submitted
// once, with device memory planned by tensor lifetime (see the .cpp).
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "net/device_weights.hpp"
#include "net/dpsnet_input.hpp"
#include "ops/op_context.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::net {

struct DpsnetOptions {
  bool initial_depth = false;  // also regress depth from the cost volume before aggregation
  bool volumes = false;        // also return the initial and refined cost volumes
  // run(): called as the device completes each stage (each ends a segment of
  // the submission, with a fence of its own), with the stage's name and the
  // share of the forward's multiply-adds done by then.
  std::function<void(const std::string& stage, double fraction)> progress;
  // Measure each stage's device time with timestamp queries (see stage_seconds).
  bool stage_timings = false;
  // Both regressions (depth and initial depth) write vkdps::mask_invalid_depth's mask with
  // this far limit, so the depth copied to a DepthTarget is masked as the host result is.
  // 0: the raw depth.
  float far_limit = 0;
};

// Device seconds of one stage of the forward, summed over views.
struct StageTime {
  std::string stage;  // "features", "cost volume", "3d network", "aggregation", "regression"
  double seconds = 0;
  ops::ConvWork work;  // the stage's conv multiply-adds
};

struct DpsnetOutputs {
  int height = 0, width = 0;                  // depth map size (the input size)
  int feature_height = 0, feature_width = 0;  // cost volume size
  std::vector<float> depth;                   // height x width, from the refined volume
  std::vector<float> confidence;              // height x width, softmax mass around depth (ops::DepthRegressionArgs)
  std::vector<float> initial_depth;           // height x width, when requested
  std::vector<float> cost;                    // labels x fh x fw, when volumes requested
  std::vector<float> refined;                 // labels x fh x fw, when volumes requested
  size_t peak_device_bytes = 0;               // allocator peak during the run
  int features_reused = 0;                    // views whose features came from the feature cache
  std::vector<StageTime> stage_seconds;       // when stage_timings was set
  double transfer_seconds = 0;                // host wall time of uploads and downloads
};

// Where record() also copies the depth map (float32 metres, row-major) on the
// device: an application's VkBuffer and/or R32_SFLOAT VkImage.
struct DepthTarget {
  VkBuffer buffer = VK_NULL_HANDLE;
  VkDeviceSize buffer_offset = 0;
  VkImage image = VK_NULL_HANDLE;
  VkImageLayout image_layout = VK_IMAGE_LAYOUT_GENERAL;  // GENERAL or TRANSFER_DST_OPTIMAL
};

class DpsnetVulkan {
 public:
  // Creates every pipeline a forward binds (see create_pipelines in the .cpp), so that the
  // first forward runs at the speed of the next ones.
  DpsnetVulkan(GpuContext& gpu, const DeviceWeights& weights);
  ~DpsnetVulkan();

  // Plans memory, uploads host inputs and records the whole forward into
  // `recorder` (begun by the caller, ours or the application's); nothing runs
  // until the caller submits. The buffers live until the next record().
  void record(const DpsnetInput& input, const DpsnetOptions& options, vk::CommandRecorder& recorder,
              const DepthTarget* target);
  // Waits for `recorder`'s submission of the recorded forward, calling the
  // options' progress as the device completes each stage; throws as
  // CommandRecorder::wait does.
  void wait(vk::CommandRecorder& recorder);
  // After the recorded work has completed: downloads the host outputs and
  // releases the forward's buffers.
  DpsnetOutputs collect();
  // After the recorded work failed to run (its submission or wait threw, e.g. device lost):
  // releases the forward's buffers, and the feature cache keeps nothing it computed.
  void discard();
  // record + submit + wait + collect.
  DpsnetOutputs run(const DpsnetInput& input, const DpsnetOptions& options = {});
  // Throws LimitExceeded, saying what would fit, when a forward of this size
  // cannot fit the device's heap next to what is allocated already.
  void check_fits(int height, int width, int labels, int source_views, bool initial_depth) const;

  // Images whose features the cache keeps (ViewInput::feature_key): the most
  // recently used, each 32 x H/4 x W/4 floats of device memory.
  static constexpr size_t kFeatureCacheImages = 16;

 private:
  struct Workspace;
  struct FeatureCache;
  class Forward;  // the stages of one forward, as in reference/dpsnet_reference.cpp
  void create_pipelines();
  void record_into_workspace(const DpsnetInput& input, const DpsnetOptions& options, vk::CommandRecorder& recorder,
                             const DepthTarget* target);
  GpuContext& gpu_;
  const DeviceWeights& weights_;
  std::unique_ptr<Workspace> workspace_;
  std::unique_ptr<FeatureCache> feature_cache_;
  std::unique_ptr<vk::CommandRecorder> recorder_;  // for run()
};

}  // namespace vkdps::net
