// The PyTorch checkpoint reader (zip and legacy formats, restricted
// unpickler) on arbitrary bytes: every tensor reachable from the object is
// decoded, then the whole DPSNet conversion runs, in float32 and float16.
#include <cstddef>
#include <cstdint>
#include <span>
#include <unordered_set>
#include <vector>

#include "vkdps/error.hpp"
#include "net/dpsnet_weights.hpp"
#include "weights/torch_checkpoint.hpp"

namespace {

// Iterative and cycle-safe: pickles can build self-referencing containers.
void decode_every_tensor(const vkdps::TorchCheckpoint& checkpoint) {
  std::vector<const vkdps::pickle::Value*> pending{&checkpoint.root()};
  std::unordered_set<const vkdps::pickle::Value*> seen;
  std::vector<double> values;
  while (!pending.empty()) {
    const vkdps::pickle::Value* value = pending.back();
    pending.pop_back();
    if (!seen.insert(value).second) continue;
    if (value->kind == vkdps::pickle::Kind::Tensor) {
      try {
        checkpoint.values(value->tensor, "tensor", values);
      } catch (const vkdps::Error&) {
      }
    }
    pending.insert(pending.end(), value->items.begin(), value->items.end());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const uint8_t> bytes(data, size);
  try {
    const vkdps::TorchCheckpoint checkpoint(bytes, "fuzz input");
    decode_every_tensor(checkpoint);
  } catch (const vkdps::Error&) {
  }
  for (const bool fp16 : {false, true}) {
    try {
      vkdps::net::convert_dpsnet_checkpoint(bytes, fp16, "fuzz input");
    } catch (const vkdps::Error&) {
    }
  }
  return 0;
}
