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

std::vector<PlannedConv> dpsnet_conv_plan() {
  const auto& arch = dpsnet_architecture();
  constexpr int kRef = Architecture::kFeatureChannels;
  // The first convs and layer1 run at half the image's size, all others at a quarter.
  auto scale_of = [](const ConvSpec& spec) {
    return spec.name.starts_with("feature_extraction.firstconv") || spec.name.starts_with("feature_extraction.layer1")
               ? 2
               : 4;
  };
  std::vector<PlannedConv> plan;
  for (const ConvSpec* spec : all_convs(arch)) {
    const bool is_3d = spec->spatial_dims == 3;
    const ops::ConvProblem whole{spec->in, spec->out, spec->kernel, spec->stride, spec->dilation, is_3d};
    const bool context = spec->name.starts_with("convs.");
    if (spec == &arch.dres0[0]) {
      plan.push_back({spec, PlannedConv::Part::Reference, {kRef, 3 * spec->out, 3, 1, 1, false}, 4, false});
      plan.push_back({spec, PlannedConv::Part::PerLabel, {spec->in - kRef, spec->out, 3, 1, 1, true}, 4, true});
    } else if (spec == &arch.context[0]) {
      ops::ConvProblem part = whole;
      part.in_channels = kRef;
      plan.push_back({spec, PlannedConv::Part::Reference, part, 4, false});
      part.in_channels = spec->in - kRef;
      plan.push_back({spec, PlannedConv::Part::PerLabel, part, 4, true});
    } else {
      plan.push_back({spec, PlannedConv::Part::Whole, whole, scale_of(*spec), is_3d || context});
    }
  }
  return plan;
}

DeviceWeights::DeviceWeights(GpuContext& gpu, const WeightsFile& file)
    : DeviceWeights(gpu, file, ConvKernelChoice(gpu.device())) {}

namespace {

// Where one conv's packed weights and epilogue lie in the device buffer, in
// floats, and the kernel they are packed for.
struct Placement {
  size_t weights, epilogue, weights_count, epilogue_count;
  ops::ConvKernel kernel;
};

// One conv to pack: its shape, its PyTorch-layout weights (`part` when they are a split
// conv's share, else the file's), bias, and where it goes for which kernel.
struct Job {
  int in, out, taps;
  std::vector<float> part;
  const float* weights;
  const float* bias;
  Placement placement;
};

// The placement comes from the packed sizes alone, so that the device buffer is made first
// and each conv is packed straight into it: the host never holds all packed weights at once
// (F(4x4)'s are 4x the file's 3x3 weights).
struct PackingPlan {
  std::vector<Job> jobs;
  std::map<std::string, Placement> placements;
  std::map<std::string, std::pair<Placement, Placement>> split_placements;  // reference, per-label
  size_t total = 0;                                                         // floats
};

// Places `problem`'s packed weights, then its epilogue, after `total`, each at
// a multiple of `alignment` floats; advances `total` past them.
Placement place(const ops::ConvProblem& problem, int taps, const ops::ConvKernel& kernel, size_t alignment,
                size_t& total) {
  auto align = [&](size_t n) { return (n + alignment - 1) / alignment * alignment; };
  Placement p;
  p.kernel = kernel;
  p.weights_count = ops::packed_weights_count(problem.in_channels, problem.out_channels, taps, p.kernel.layout);
  p.epilogue_count = ops::packed_epilogue_count(problem.out_channels);
  p.weights = align(total);
  p.epilogue = align(p.weights + p.weights_count);
  total = p.epilogue + p.epilogue_count;
  return p;
}

PackingPlan plan_packing(const WeightsFile& file, const ConvKernelChoice& choice, size_t alignment) {
  PackingPlan plan;
  constexpr int kRef = Architecture::kFeatureChannels;
  for (const PlannedConv& planned : dpsnet_conv_plan()) {
    const ConvSpec& spec = *planned.spec;
    const auto& w = file.tensor(spec.name + ".weight");
    const int taps = static_cast<int>(w.values.size() / (static_cast<size_t>(spec.out) * spec.in));
    const ops::ConvProblem& problem = planned.problem;
    const int part_taps = problem.is_3d == (spec.spatial_dims == 3) ? taps : 9;
    // Each conv is packed for the kernel the recorders will run it with on this device.
    const Placement p = place(problem, part_taps, choice.kernel(problem), alignment, plan.total);
    Job job{problem.in_channels, problem.out_channels, part_taps, {}, w.values.data(), nullptr, p};
    const float* bias = spec.has_bias ? file.tensor(spec.name + ".bias").values.data() : nullptr;
    switch (planned.part) {
      case PlannedConv::Part::Whole:
        job.bias = bias;
        plan.placements[spec.name] = p;
        break;
      case PlannedConv::Part::Reference:
        // dres0.0's reference part sums its depth taps; context0's is its first 32 channels.
        job.part = spec.spatial_dims == 3 ? reference_depth_sums(w.values, spec.out, spec.in, kRef)
                                          : input_channels(w.values, spec.out, spec.in, taps, 0, kRef);
        plan.split_placements[spec.name].first = p;
        break;
      case PlannedConv::Part::PerLabel:
        // The (batch-norm folded) bias stays with the per-label part.
        job.part = input_channels(w.values, spec.out, spec.in, taps, kRef, spec.in - kRef);
        job.bias = bias;
        plan.split_placements[spec.name].second = p;
        break;
    }
    plan.jobs.push_back(std::move(job));
  }
  return plan;
}

// Packs each job into its place in `buffer`, dropping its host share once uploaded.
void upload_packed(GpuContext& gpu, vk::Buffer& buffer, std::vector<Job>& jobs) {
  for (Job& job : jobs) {
    const Placement& p = job.placement;
    const auto packed = ops::pack_conv(job.in, job.out, job.taps, job.part.empty() ? job.weights : job.part.data(),
                                       job.bias, nullptr, nullptr, p.kernel.layout);
    gpu.upload(buffer, packed.weights.data(), packed.weights.size() * 4, p.weights * 4);
    gpu.upload(buffer, packed.epilogue.data(), packed.epilogue.size() * 4, p.epilogue * 4);
    job.part = {};
  }
}

}  // namespace

DeviceWeights::DeviceWeights(GpuContext& gpu, const WeightsFile& file, const ConvKernelChoice& choice) {
  validate_dpsnet_weights(file, "weights");
  // Each packed array starts at a multiple of the binding alignments (and of 16
  // bytes, for the shaders' float4 texels), so its binding has base index 0.
  const size_t alignment = ops::conv_weights_alignment_bytes(gpu.device()) / 4;
  PackingPlan plan = plan_packing(file, choice, alignment);
  buffer_ = gpu.create_buffer(plan.total * 4);
  upload_packed(gpu, buffer_, plan.jobs);
  ops::DeviceSpan all{buffer_.handle(), 0, plan.total};
  auto weights = [&](const Placement& p) -> ops::ConvWeights {
    return {all.sub(p.weights, p.weights_count), all.sub(p.epilogue, p.epilogue_count), p.kernel};
  };
  for (const auto& [name, p] : plan.placements) convs_[name] = weights(p);
  for (const auto& [name, p] : plan.split_placements) splits_[name] = {weights(p.first), weights(p.second)};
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
