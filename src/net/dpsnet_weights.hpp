// DPSNet's weights as the architecture (net/dpsnet_architecture.hpp) implies
// them: the tensors a weights file must hold, and the check that it does.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "weights/weights_file.hpp"

namespace vkdps::net {

using WeightSchema = std::vector<std::pair<std::string, std::vector<int64_t>>>;

// The exact set of tensors DPSNet needs (name -> shape) in all_convs() order:
// every convolution's folded weight, plus a bias for each one followed by a
// BatchNorm in the checkpoint (weights/FORMAT.md, "DPSNet tensor names").
WeightSchema dpsnet_weight_schema();

// Throws InvalidInput unless `file` holds exactly the DPSNet tensors with the
// right shapes and finite values. The message names the first few missing,
// unexpected and misshapen tensors with counts, or the tensor and index of the
// first non-finite value.
void validate_dpsnet_weights(const WeightsFile& file, const std::string& name_for_errors);

}  // namespace vkdps::net
