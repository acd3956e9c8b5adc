// DPSNet's forward on Vulkan: recorded into one command buffer, submitted
// once, with device memory planned by tensor lifetime (see the .cpp).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "net/device_weights.hpp"
#include "net/dpsnet_input.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::net {

struct DpsnetOptions {
  bool initial_depth = false;  // also regress depth from the cost volume before aggregation
  bool volumes = false;        // also return the initial and refined cost volumes
  // Called with a stage name and the seconds since run() started.
  std::function<void(const std::string& stage, double seconds)> progress;
  // Measure each stage's device time with timestamp queries (see stage_seconds).
  bool stage_timings = false;
};

// Device seconds of one stage of the forward, summed over views.
struct StageTime {
  std::string stage;  // "features", "cost volume", "3d network", "aggregation", "regression"
  double seconds = 0;
};

struct DpsnetOutputs {
  int height = 0, width = 0;                  // depth map size (the input size)
  int feature_height = 0, feature_width = 0;  // cost volume size
  std::vector<float> depth;                   // height x width, from the refined volume
  std::vector<float> initial_depth;           // height x width, when requested
  std::vector<float> cost;                    // labels x fh x fw, when volumes requested
  std::vector<float> refined;                 // labels x fh x fw, when volumes requested
  size_t peak_device_bytes = 0;               // allocator peak during the run
  std::vector<StageTime> stage_seconds;       // when stage_timings was set
  double transfer_seconds = 0;                // host wall time of uploads and downloads
};

class DpsnetVulkan {
 public:
  DpsnetVulkan(GpuContext& gpu, const DeviceWeights& weights);
  DpsnetOutputs run(const DpsnetInput& input, const DpsnetOptions& options = {});

 private:
  GpuContext& gpu_;
  const DeviceWeights& weights_;
};

}  // namespace vkdps::net
