#include "net/dpsnet_weights.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include "net/dpsnet_architecture.hpp"
#include "util/text.hpp"
#include "vkdps/error.hpp"
#include "weights/checkpoint_conversion.hpp"

namespace vkdps::net {
namespace {

// Folding BatchNorm (eps 1e-5) multiplies a weight by gamma / sqrt(var + eps),
// at most 316 gamma: trained weights of magnitude ~1 stay far below this.
// Weights beyond it overflow float32 within a few layers, and the forward
// then gives one depth everywhere.
constexpr float kMaxWeight = 1e6f;

}  // namespace

WeightSchema dpsnet_weight_schema() {
  WeightSchema schema;
  for (const ConvSpec* spec : all_convs(dpsnet_architecture())) {
    std::vector<int64_t> shape{spec->out, spec->in};
    shape.insert(shape.end(), spec->spatial_dims, spec->kernel);
    schema.emplace_back(spec->name + ".weight", std::move(shape));
    // A convolution followed by BatchNorm: the bias the folded BN leaves.
    if (spec->has_bias) schema.emplace_back(spec->name + ".bias", std::vector<int64_t>{spec->out});
  }
  return schema;
}

void validate_dpsnet_weights(const WeightsFile& file, const std::string& name_for_errors) {
  auto fail = [&](const std::string& what) { throw Error(ErrorCode::InvalidInput, name_for_errors + ": " + what); };
  const WeightsHeader& header = file.header();
  if (header.architecture != "dpsnet") fail("architecture is '" + header.architecture + "', expected 'dpsnet'");
  if (header.feature_channels != Architecture::kFeatureChannels) {
    fail("feature channel count is " + std::to_string(header.feature_channels) + ", DPSNet's is " +
         std::to_string(Architecture::kFeatureChannels));
  }
  const WeightSchema schema = dpsnet_weight_schema();
  std::vector<std::string> missing;
  std::vector<std::string> misshapen;
  std::unordered_set<std::string> expected;
  for (const auto& [name, shape] : schema) {
    expected.insert(name);
    if (!file.has(name)) {
      missing.push_back(name);
    } else if (file.tensor(name).shape != shape) {
      misshapen.push_back(name + " is " + shape_text(file.tensor(name).shape) + ", expected " + shape_text(shape));
    }
  }
  std::vector<std::string> unexpected;
  for (const WeightTensor& tensor : file.tensors()) {
    if (!expected.count(tensor.name)) unexpected.push_back(tensor.name);
  }
  const std::string problems = mismatch_text(missing, unexpected, misshapen, "tensor");
  if (!problems.empty()) fail("not DPSNet weights: " + problems);
  for (const auto& [name, shape] : schema) {
    const std::vector<float>& values = file.tensor(name).values;
    const auto bad = std::find_if(values.begin(), values.end(), [](float v) { return !std::isfinite(v); });
    if (bad != values.end()) {
      fail("tensor '" + name + "' has a non-finite value (" + std::to_string(*bad) + ") at index " +
           std::to_string(bad - values.begin()));
    }
    const auto huge = std::find_if(values.begin(), values.end(), [](float v) { return std::fabs(v) > kMaxWeight; });
    if (huge != values.end()) {
      fail("tensor '" + name + "' has the value " + std::to_string(*huge) + " at index " +
           std::to_string(huge - values.begin()) + ", beyond the " + std::to_string(kMaxWeight) +
           " a trained network's folded weights stay within (its activations would overflow float32)");
    }
  }
}

std::vector<WeightTensor> convert_dpsnet_checkpoint(std::span<const uint8_t> bytes, bool fp16,
                                                    const std::string& name_for_errors) {
  return convert_checkpoint(bytes, dpsnet_weight_schema(), "DPSNet", fp16, name_for_errors);
}

}  // namespace vkdps::net
