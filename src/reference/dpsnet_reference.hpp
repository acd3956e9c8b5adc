// DPSNet's forward on the CPU, built from the reference ops: the oracle the
// Vulkan network is validated against, stage by stage.
#pragma once

#include <vector>

#include "net/dpsnet_input.hpp"
#include "weights/weights_file.hpp"

namespace vkdps::reference {

struct DpsnetReferenceOutputs {
  int feature_height = 0, feature_width = 0;
  std::vector<std::vector<float>> features;  // per view (reference first): 32 x fh x fw
  std::vector<float> cost;                   // labels x fh x fw, mean over source views
  std::vector<float> refined;                // labels x fh x fw
  std::vector<float> depth;                  // H x W from refined
  std::vector<float> initial_depth;          // H x W from cost
};

DpsnetReferenceOutputs dpsnet_forward(const WeightsFile& weights, const net::DpsnetInput& input);

}  // namespace vkdps::reference
