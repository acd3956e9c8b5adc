#include "net/random_weights.hpp"

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "net/dpsnet_weights.hpp"

namespace vkdps::net {

WeightsFile random_dpsnet_weights(uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<WeightTensor> tensors;
  for (const auto& [name, shape] : dpsnet_weight_schema()) {
    WeightTensor t{name, shape, {}};
    size_t count = 1, fan_in = 1;
    for (size_t d = 0; d < shape.size(); ++d) {
      count *= static_cast<size_t>(shape[d]);
      if (d > 0) fan_in *= static_cast<size_t>(shape[d]);
    }
    bool bias = name.size() > 5 && name.compare(name.size() - 5, 5, ".bias") == 0;
    // Residual branches (conv2 of a block) get a smaller gain so the sum stays bounded.
    bool residual_branch = name.find(".conv2.") != std::string::npos || name.find(".2.0.weight") != std::string::npos;
    float bound = bias ? 0.1f : (residual_branch ? 0.5f : 1.4f) * std::sqrt(3.0f / static_cast<float>(fan_in));
    std::uniform_real_distribution<float> dist(-bound, bound);
    t.values.resize(count);
    for (auto& v : t.values) v = dist(rng);
    tensors.push_back(std::move(t));
  }
  return WeightsFile::parse(WeightsFile::serialize(WeightsHeader{}, tensors, false), "random weights");
}

}  // namespace vkdps::net
