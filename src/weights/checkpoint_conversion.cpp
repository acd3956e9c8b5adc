// Mirrors weights/convert_checkpoint.py step for step (load_state_dict,
// check_state_dict, fold), including the order in which problems are found
// and the words of every message, so both converters fail alike too.
#include "weights/checkpoint_conversion.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <optional>
#include <unordered_map>
#include <unordered_set>
#include <utility>

#include "util/text.hpp"
#include "vkdps/error.hpp"
#include "weights/half_float.hpp"
#include "weights/torch_checkpoint.hpp"

namespace vkdps {
namespace {

using pickle::Kind;
using pickle::Value;

constexpr double kBnEps = 1e-5;
constexpr const char* kBnEntries[] = {"weight", "bias", "running_mean", "running_var"};

[[noreturn]] void fail(const std::string& name, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, name + ": " + what);
}

struct Convolution {
  std::string conv;               // "X" of "X.weight"
  std::optional<std::string> bn;  // "B" of "B.weight", "B.bias", ...
  std::vector<int64_t> shape;
};

// dpsnet_convolutions() of the Python converter, derived from the weights
// schema: a convolution with a bias is followed by a BatchNorm whose key is
// the convolution's with its final "0" replaced by "1".
std::vector<Convolution> convolutions_of(const WeightSchema& schema) {
  std::vector<Convolution> convs;
  for (size_t i = 0; i < schema.size(); ++i) {
    const std::string& name = schema[i].first;
    if (!name.ends_with(".weight")) continue;
    Convolution c{name.substr(0, name.size() - 7), std::nullopt, schema[i].second};
    if (i + 1 < schema.size() && schema[i + 1].first == c.conv + ".bias") {
      c.bn = c.conv.substr(0, c.conv.size() - 1) + "1";
    }
    convs.push_back(std::move(c));
  }
  return convs;
}

// load_state_dict(): the entries in checkpoint order, `module.` stripped,
// num_batches_tracked dropped.
std::vector<std::pair<std::string, const Value*>> load_state_dict(const Value& root, const std::string& not_a,
                                                                  const std::string& file) {
  const Value* checkpoint = &root;
  if (root.kind == Kind::Dict) {
    const Value* inner = root.get("state_dict");
    if (inner && inner->kind == Kind::Dict) checkpoint = inner;
  }
  bool string_keys = checkpoint->kind == Kind::Dict;
  for (size_t i = 0; string_keys && i < checkpoint->items.size(); i += 2) {
    string_keys = checkpoint->items[i]->kind == Kind::String;
  }
  if (!string_keys) {
    fail(file, not_a + "expected a state dict or a dict with 'state_dict'");
  }
  std::vector<std::pair<std::string, const Value*>> state;
  std::unordered_map<std::string, size_t> seen;
  for (size_t i = 0; i < checkpoint->items.size(); i += 2) {
    const std::string& key = checkpoint->items[i]->text;
    std::string name = key.starts_with("module.") ? key.substr(7) : key;
    if (name.ends_with(".num_batches_tracked")) continue;
    if (!seen.emplace(name, state.size()).second) fail(file, not_a + "key " + name + " appears twice");
    state.emplace_back(std::move(name), checkpoint->items[i + 1]);
  }
  return state;
}

// The float32 nearest to `value` as numpy's astype rounds it, or nullopt when
// that is not finite (static_cast is undefined beyond FLT_MAX, so that range
// is rounded here).
std::optional<float> to_float32(double value) {
  // Halfway between FLT_MAX and 2^128: from here on, round to nearest gives inf.
  constexpr double kOverflow = static_cast<double>(FLT_MAX) + 0x1p103;
  if (!std::isfinite(value) || std::fabs(value) >= kOverflow) return std::nullopt;
  if (std::fabs(value) > FLT_MAX) return value > 0 ? FLT_MAX : -FLT_MAX;
  return static_cast<float>(value);
}

using StateByName = std::unordered_map<std::string, const Value*>;
using ExpectedKeys = std::vector<std::pair<std::string, std::vector<int64_t>>>;

// The keys check_state_dict() expects, in network order, with their shapes.
ExpectedKeys expected_keys(const std::vector<Convolution>& convs) {
  ExpectedKeys expected;
  for (const Convolution& c : convs) {
    expected.emplace_back(c.conv + ".weight", c.shape);
    if (c.bn) {
      for (const char* entry : kBnEntries) expected.emplace_back(*c.bn + "." + entry, std::vector<int64_t>{c.shape[0]});
    }
  }
  return expected;
}

// check_state_dict(): every expected key present as a floating-point tensor of
// its shape, and no other key.
void check_state_dict(const std::vector<std::pair<std::string, const Value*>>& state, const StateByName& by_name,
                      const ExpectedKeys& expected, const std::string& not_a, const std::string& file) {
  std::unordered_set<std::string> expected_names;
  for (const auto& [key, shape] : expected) expected_names.insert(key);
  std::vector<std::string> missing, unexpected, misshapen;
  for (const auto& [key, shape] : expected) {
    const auto it = by_name.find(key);
    if (it == by_name.end()) {
      missing.push_back(key);
      continue;
    }
    const Value* value = it->second;
    if (value->kind != Kind::Tensor || !pickle::is_floating_point(value->tensor.storage->storage.type)) {
      misshapen.push_back(key + " is not a floating-point tensor");
    } else if (value->tensor.shape != shape) {
      misshapen.push_back(key + " is " + shape_text(value->tensor.shape) + ", expected " + shape_text(shape));
    }
  }
  for (const auto& [name, value] : state) {
    if (!expected_names.count(name)) unexpected.push_back(name);
  }
  const std::string problems = mismatch_text(missing, unexpected, misshapen, "key");
  if (!problems.empty()) fail(file, not_a + problems);
}

void decode(const TorchCheckpoint& checkpoint, const StateByName& by_name, const std::string& key,
            std::vector<double>& out) {
  checkpoint.values(by_name.at(key)->tensor, key, out);
}

// Every tensor is finite before anything is folded, as in the Python
// converter, so the first problem reported is the same. Tensors are decoded
// again for folding rather than kept, so that at most a few are held in
// double at a time.
void check_finite(const TorchCheckpoint& checkpoint, const StateByName& by_name, const ExpectedKeys& expected,
                  const std::string& file) {
  std::vector<double> values;
  for (const auto& [key, shape] : expected) {
    decode(checkpoint, by_name, key, values);
    if (!std::all_of(values.begin(), values.end(), [](double x) { return std::isfinite(x); })) {
      fail(file, key + " holds non-finite values");
    }
  }
}

// A folded tensor rounded from float64 to the stored type; a value that is not
// finite there is an error.
WeightTensor rounded_tensor(const std::string& name, std::vector<int64_t> shape, const std::vector<double>& data,
                            bool fp16, const std::string& file) {
  const char* dtype_name = fp16 ? "float16" : "float32";
  WeightTensor tensor{name, std::move(shape), {}};
  tensor.values.reserve(data.size());
  for (const double x : data) {
    std::optional<float> stored;
    if (fp16) {
      const float half = half_to_float(double_to_half(x));
      if (std::isfinite(half)) stored = half;
    } else {
      stored = to_float32(x);
    }
    if (!stored) {
      fail(file, "folded " + name + " is not finite in " + dtype_name + " (a negative running_var, or too large for " +
                     dtype_name + ")");
    }
    tensor.values.push_back(*stored);
  }
  return tensor;
}

// fold(): each BatchNorm folded into the convolution before it, in float64;
// returns the folded bias and scales `weight` in place.
std::vector<double> fold_batch_norm(const TorchCheckpoint& checkpoint, const StateByName& by_name,
                                    const std::string& bn, std::vector<double>& weight) {
  std::vector<double> gamma, beta, mean, var;
  decode(checkpoint, by_name, bn + ".weight", gamma);
  decode(checkpoint, by_name, bn + ".bias", beta);
  decode(checkpoint, by_name, bn + ".running_mean", mean);
  decode(checkpoint, by_name, bn + ".running_var", var);
  const size_t per_channel = weight.size() / gamma.size();
  std::vector<double> bias(gamma.size());
  for (size_t o = 0; o < gamma.size(); ++o) {
    const double scale = gamma[o] / std::sqrt(var[o] + kBnEps);
    for (size_t i = 0; i < per_channel; ++i) weight[o * per_channel + i] *= scale;
    bias[o] = beta[o] - mean[o] * scale;
  }
  return bias;
}

}  // namespace

std::vector<WeightTensor> convert_checkpoint(std::span<const uint8_t> bytes, const WeightSchema& schema,
                                             const std::string& model, bool fp16, const std::string& file) {
  const std::string not_a = "not a " + model + " checkpoint: ";
  const TorchCheckpoint checkpoint(bytes, file);
  const auto state = load_state_dict(checkpoint.root(), not_a, file);
  StateByName by_name;
  for (const auto& [name, value] : state) by_name.emplace(name, value);
  const std::vector<Convolution> convs = convolutions_of(schema);
  const ExpectedKeys expected = expected_keys(convs);
  check_state_dict(state, by_name, expected, not_a, file);
  check_finite(checkpoint, by_name, expected, file);

  std::vector<WeightTensor> tensors;
  std::vector<double> weight;
  for (const Convolution& c : convs) {
    decode(checkpoint, by_name, c.conv + ".weight", weight);
    if (!c.bn) {
      tensors.push_back(rounded_tensor(c.conv + ".weight", c.shape, weight, fp16, file));
      continue;
    }
    const std::vector<double> bias = fold_batch_norm(checkpoint, by_name, *c.bn, weight);
    tensors.push_back(rounded_tensor(c.conv + ".weight", c.shape, weight, fp16, file));
    tensors.push_back(rounded_tensor(c.conv + ".bias", {c.shape[0]}, bias, fp16, file));
  }
  return tensors;
}

}  // namespace vkdps
