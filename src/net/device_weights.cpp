#include "net/device_weights.hpp"

#include <algorithm>

#include "net/dpsnet_weights.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

// Input channels [first, first + count) of PyTorch-layout weights [out][in][taps].
std::vector<float> input_channels(const std::vector<float>& w, int out, int in, int taps, int first, int count) {
  std::vector<float> part(static_cast<size_t>(out) * count * taps);
  for (int o = 0; o < out; ++o)
    for (int i = 0; i < count; ++i)
      std::copy_n(w.begin() + (static_cast<size_t>(o) * in + first + i) * taps, taps,
                  part.begin() + (static_cast<size_t>(o) * count + i) * taps);
  return part;
}

// dres0.0's reference part as a 2D conv 32 -> 96 (see SplitConv): per output
// channel o, map m sums the 3x3 kernels of the depth taps that map keeps.
std::vector<float> reference_depth_sums(const std::vector<float>& w, int out, int in, int ref) {
  static const bool kKeeps[3][3] = {{true, true, true}, {false, true, true}, {true, true, false}};
  std::vector<float> sums(static_cast<size_t>(3) * out * ref * 9);
  for (int m = 0; m < 3; ++m)
    for (int o = 0; o < out; ++o)
      for (int i = 0; i < ref; ++i)
        for (int t = 0; t < 9; ++t) {
          double sum = 0;  // summed in float64, rounded once
          for (int kd = 0; kd < 3; ++kd)
            if (kKeeps[m][kd]) sum += w[((static_cast<size_t>(o) * in + i) * 3 + kd) * 9 + t];
          sums[((static_cast<size_t>(m) * out + o) * ref + i) * 9 + t] = static_cast<float>(sum);
        }
  return sums;
}

}  // namespace

DeviceWeights::DeviceWeights(GpuContext& gpu, const WeightsFile& file, std::optional<ops::ConvTarget> target_override) {
  validate_dpsnet_weights(file, "weights");
  const auto& arch = dpsnet_architecture();
  // Each packed array starts at a multiple of the binding alignments (and of 16
  // bytes, for the shaders' float4 texels), so its binding has base index 0.
  const size_t alignment = ops::conv_weights_alignment_bytes(gpu.device()) / 4;
  auto align = [&](size_t n) { return (n + alignment - 1) / alignment * alignment; };
  struct Placement {
    size_t weights, epilogue, weights_count, epilogue_count;
    ops::ConvLayout layout;
  };
  // One conv to pack: its shape, its PyTorch-layout weights (`part` when they are a split
  // conv's share, else the file's), bias, and where it goes in which layout.
  struct Job {
    int in, out, taps;
    std::vector<float> part;
    const float* weights;
    const float* bias;
    Placement placement;
  };
  std::vector<Job> jobs;
  size_t total = 0;
  // The placement comes from the packed sizes alone, so that the device buffer is made first
  // and each conv is packed straight into it: the host never holds all packed weights at once
  // (F(4x4)'s are 4x the file's 3x3 weights).
  auto place = [&](int in, int out, int taps, std::vector<float> part, const float* weights, const float* bias,
                   ops::ConvLayout layout) {
    Placement p;
    p.weights_count = ops::packed_weights_count(in, out, taps, layout);
    p.epilogue_count = ops::packed_epilogue_count(out);
    p.weights = align(total);
    p.epilogue = align(p.weights + p.weights_count);
    total = p.epilogue + p.epilogue_count;
    p.layout = layout;
    jobs.push_back({in, out, taps, std::move(part), weights, bias, p});
    return p;
  };
  // Each conv is packed for the kernel the recorders will run it with on this device (Winograd
  // for 3x3 stride-1 convs of more than 4 output channels, see ops::conv2d_layout / conv3d_layout).
  const ops::ConvTarget target = target_override.value_or(ops::conv_target(gpu.device()));
  auto layout_2d = [target](int in, int out, const ConvSpec& spec) {
    return ops::conv2d_layout(in, out, spec.kernel, spec.stride, spec.dilation, target);
  };
  std::map<std::string, Placement> placements;
  std::map<std::string, std::pair<Placement, Placement>> split_placements;
  constexpr int kRef = Architecture::kFeatureChannels;
  for (const ConvSpec* spec : all_convs(arch)) {
    const auto& w = file.tensor(spec->name + ".weight");
    const float* bias = spec->has_bias ? file.tensor(spec->name + ".bias").values.data() : nullptr;
    int taps = 1;
    for (size_t d = 2; d < w.shape.size(); ++d) taps *= static_cast<int>(w.shape[d]);
    const bool is_3d = w.shape.size() == 5;
    if (spec == &arch.dres0[0]) {
      const int rest = spec->in - kRef;
      split_placements[spec->name] = {
          place(kRef, 3 * spec->out, 9, reference_depth_sums(w.values, spec->out, spec->in, kRef), nullptr, nullptr,
                layout_2d(kRef, 3 * spec->out, *spec)),
          place(rest, spec->out, taps, input_channels(w.values, spec->out, spec->in, taps, kRef, rest), nullptr, bias,
                ops::conv3d_layout(rest, spec->out, target))};
    } else if (spec == &arch.context[0]) {
      const int rest = spec->in - kRef;
      split_placements[spec->name] = {
          place(kRef, spec->out, taps, input_channels(w.values, spec->out, spec->in, taps, 0, kRef), nullptr, nullptr,
                layout_2d(kRef, spec->out, *spec)),
          place(rest, spec->out, taps, input_channels(w.values, spec->out, spec->in, taps, kRef, rest), nullptr, bias,
                layout_2d(rest, spec->out, *spec))};
    } else {
      const ops::ConvLayout layout =
          is_3d ? ops::conv3d_layout(spec->in, spec->out, target) : layout_2d(spec->in, spec->out, *spec);
      placements[spec->name] = place(spec->in, spec->out, taps, {}, w.values.data(), bias, layout);
    }
  }
  buffer_ = gpu.create_buffer(total * 4);
  for (Job& job : jobs) {
    const Placement& p = job.placement;
    const auto packed = ops::pack_conv(job.in, job.out, job.taps, job.part.empty() ? job.weights : job.part.data(),
                                       job.bias, nullptr, nullptr, p.layout);
    gpu.upload(buffer_, packed.weights.data(), packed.weights.size() * 4, p.weights * 4);
    gpu.upload(buffer_, packed.epilogue.data(), packed.epilogue.size() * 4, p.epilogue * 4);
    job.part = {};
  }
  ops::DeviceSpan all{buffer_.handle(), 0, total};
  auto weights = [&](const Placement& p) -> ops::ConvWeights {
    return {all.sub(p.weights, p.weights_count), all.sub(p.epilogue, p.epilogue_count), p.layout};
  };
  for (const auto& [name, p] : placements) convs_[name] = weights(p);
  for (const auto& [name, p] : split_placements) splits_[name] = {weights(p.first), weights(p.second)};
}

const ops::ConvWeights& DeviceWeights::conv(const ConvSpec& spec) const {
  auto it = convs_.find(spec.name);
  if (it == convs_.end()) throw Error(ErrorCode::InvalidArgument, "no device weights for " + spec.name);
  return it->second;
}

const SplitConv& DeviceWeights::split(const ConvSpec& spec) const {
  auto it = splits_.find(spec.name);
  if (it == splits_.end()) throw Error(ErrorCode::InvalidArgument, "no split device weights for " + spec.name);
  return it->second;
}

}  // namespace vkdps::net
