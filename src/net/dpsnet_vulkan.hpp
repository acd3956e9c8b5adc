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
};

struct DpsnetOutputs {
  int height = 0, width = 0;                  // depth map size (the input size)
  int feature_height = 0, feature_width = 0;  // cost volume size
  std::vector<float> depth;                   // height x width, from the refined volume
  std::vector<float> initial_depth;           // height x width, when requested
  std::vector<float> cost;                    // labels x fh x fw, when volumes requested
  std::vector<float> refined;                 // labels x fh x fw, when volumes requested
  size_t peak_device_bytes = 0;               // allocator peak during the run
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
