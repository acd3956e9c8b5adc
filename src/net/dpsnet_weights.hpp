// DPSNet's weights as the architecture (net/dpsnet_architecture.hpp) implies
// them: the tensors a weights file must hold, and the check that it does.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "weights/weights_file.hpp"

namespace vkdps::net {

// The exact set of tensors DPSNet needs (name -> shape) in all_convs() order:
// every convolution's folded weight, plus a bias for each one followed by a
// BatchNorm in the checkpoint (weights/FORMAT.md, "DPSNet tensor names").
WeightSchema dpsnet_weight_schema();

// Throws InvalidInput unless `file` holds exactly the DPSNet tensors with the
// right shapes and finite values. The message names the first few missing,
// unexpected and misshapen tensors with counts, or the tensor and index of the
// first non-finite value.
void validate_dpsnet_weights(const WeightsFile& file, const std::string& name_for_errors);

// The official DPSNet checkpoint (a torch.save file) to the folded tensors of
// a weights file in dpsnet_weight_schema() order: convert_checkpoint()
// (weights/checkpoint_conversion.hpp) with DPSNet's schema.
std::vector<WeightTensor> convert_dpsnet_checkpoint(std::span<const uint8_t> bytes, bool fp16,
                                                    const std::string& name_for_errors);

}  // namespace vkdps::net
