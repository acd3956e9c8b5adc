// DPSNet weights with random values, scaled so activations stay O(1) through
// the 25 residual blocks and the softmax over labels is neither saturated nor
// uniform: useless for depth, a stand-in for the trained checkpoint in
// plumbing, tests and benchmarks (`vkdps make-weights --random`).
#pragma once

#include <cstdint>

#include "weights/weights_file.hpp"

namespace vkdps::net {

// The same seed gives the same weights on every machine (std::mt19937 and
// uniform_real_distribution over float as libstdc++ implements them).
WeightsFile random_dpsnet_weights(uint32_t seed);

}  // namespace vkdps::net
