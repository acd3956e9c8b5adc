// Reader and writer for the flat vkdps weights format (weights/FORMAT.md).
// Files come from weights/convert_checkpoint.py with BatchNorm already folded,
// so the engine only ever sees convolution weights and biases.
#pragma once

#include <cstdint>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace vkdps {

// The tensors a network's weights file holds (name -> shape), in file order.
// The network layer owns its schema (net/dpsnet_weights.hpp) and hands it to
// the readers here.
using WeightSchema = std::vector<std::pair<std::string, std::vector<int64_t>>>;

struct WeightTensor {
  std::string name;
  std::vector<int64_t> shape;  // outermost first, PyTorch layout
  std::vector<float> values;   // C order; fp16 data is decoded to float on load
};

// The header fields a reader uses. The format also records the model's
// default label count and minimum depth; the reader checks them, the writer
// stores vkdps::kDefaultLabels and kDefaultMinDepth, and nothing else reads
// them: a request's own values (DepthRequest) are what a forward uses.
struct WeightsHeader {
  std::string architecture = "dpsnet";
  int feature_channels = 32;
};

class WeightsFile {
 public:
  // Reads and parses the file at `path`. Throws vkdps::Error(InvalidInput,
  // "<path>: <what is wrong>") for unreadable, oversized or malformed files.
  static WeightsFile load(const std::string& path);
  // Parses an in-memory file; every check of load() applies, messages start
  // with `name_for_errors`.
  static WeightsFile parse(const std::vector<uint8_t>& bytes, const std::string& name_for_errors);

  const WeightsHeader& header() const { return header_; }
  // Throws InvalidInput naming the missing tensor.
  const WeightTensor& tensor(const std::string& name) const;
  bool has(const std::string& name) const { return index_.count(name) != 0; }
  // In file table order.
  const std::vector<WeightTensor>& tensors() const { return tensors_; }

  // Encodes a file, tensors in the given order. Throws InvalidArgument for
  // tensors the format cannot hold (bad names, duplicates, rank, value count
  // not matching the shape). Values are not checked for finiteness, so tests
  // can build files that validate_dpsnet_weights() must reject.
  static std::vector<uint8_t> serialize(const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                                        bool fp16);
  // serialize() written to a temporary file next to `path`, then renamed over
  // it, so readers never see a half-written file. Throws Io on write failure.
  static void save(const std::string& path, const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                   bool fp16);

 private:
  WeightsHeader header_;
  std::vector<WeightTensor> tensors_;
  std::unordered_map<std::string, size_t> index_;  // name -> position in tensors_
};

}  // namespace vkdps
