// A PyTorch checkpoint to the tensors of a vkdps weights file, for a network
// whose schema the caller hands down (net/dpsnet_weights.hpp has DPSNet's):
// weights/convert_checkpoint.py's checks and BatchNorm folding, in C++, so
// that converting needs neither Python nor PyTorch and never runs code from
// the checkpoint. The two produce byte-identical files (a test keeps the
// Python converter as the oracle).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "weights/weights_file.hpp"

namespace vkdps {

// DPSNet's checkpoint is 17 MB; the cap only keeps a bogus path from exhausting memory.
inline constexpr uint64_t kMaxCheckpointBytes = uint64_t{1} << 30;

// The folded tensors in `schema` order, values rounded to float32, or to
// float16 when `fp16` (held in floats, exactly). In the schema, a tensor
// "X.weight" followed by "X.bias" is a convolution followed by a BatchNorm
// whose key is X with its final "0" replaced by "1". Accepts a state dict or
// a dict with a 'state_dict' entry, keys with or without `module.`, with or
// without num_batches_tracked. Throws vkdps::Error(InvalidInput,
// "<name_for_errors>: ...") for files that are not checkpoints, refer to
// anything but tensors and plain values, or are not `model`'s ("not a
// <model> checkpoint: ...").
std::vector<WeightTensor> convert_checkpoint(std::span<const uint8_t> bytes, const WeightSchema& schema,
                                             const std::string& model, bool fp16, const std::string& name_for_errors);

}  // namespace vkdps
