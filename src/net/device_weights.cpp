#include "net/device_weights.hpp"

#include <algorithm>

#include "vkdps/error.hpp"

namespace vkdps::net {

DeviceWeights::DeviceWeights(GpuContext& gpu, const WeightsFile& file) {
  validate_dpsnet_weights(file, "weights");
  const auto& arch = dpsnet_architecture();
  // Each packed array starts at a multiple of the binding alignments (and of 16
  // bytes, for the shaders' float4 texels), so its binding has base index 0.
  const size_t alignment = ops::conv_weights_alignment_bytes(gpu.device()) / 4;
  auto align = [&](size_t n) { return (n + alignment - 1) / alignment * alignment; };
  std::vector<float> packed_all;
  struct Placement {
    size_t weights, epilogue, weights_count, epilogue_count;
    ops::ConvLayout layout;
  };
  std::map<std::string, Placement> placements;
  for (const ConvSpec* spec : all_convs(arch)) {
    const auto& w = file.tensor(spec->name + ".weight");
    const float* bias = spec->has_bias ? file.tensor(spec->name + ".bias").values.data() : nullptr;
    int taps = 1;
    for (size_t d = 2; d < w.shape.size(); ++d) taps *= static_cast<int>(w.shape[d]);
    // Each conv is packed for the kernel the recorders will run it with (Winograd for 3x3
    // stride-1 convs of more than 4 output channels, see ops::conv2d_layout / conv3d_layout).
    const bool is_3d = w.shape.size() == 5;
    const ops::ConvLayout layout = is_3d ? ops::conv3d_layout(spec->in, spec->out)
                                         : ops::conv2d_layout(spec->in, spec->out, spec->kernel, spec->stride, spec->dilation);
    auto packed = ops::pack_conv(spec->in, spec->out, taps, w.values.data(), bias, nullptr, nullptr, layout);
    Placement p;
    p.weights = align(packed_all.size());
    packed_all.resize(p.weights, 0.0f);
    packed_all.insert(packed_all.end(), packed.weights.begin(), packed.weights.end());
    p.epilogue = align(packed_all.size());
    packed_all.resize(p.epilogue, 0.0f);
    packed_all.insert(packed_all.end(), packed.epilogue.begin(), packed.epilogue.end());
    p.weights_count = packed.weights.size();
    p.epilogue_count = packed.epilogue.size();
    p.layout = packed.layout;
    placements[spec->name] = p;
  }
  buffer_ = gpu.create_buffer(packed_all.size() * 4);
  gpu.upload(buffer_, packed_all.data(), packed_all.size() * 4);
  ops::DeviceSpan all{buffer_.handle(), 0, packed_all.size()};
  for (const auto& [name, p] : placements)
    convs_[name] = {all.sub(p.weights, p.weights_count), all.sub(p.epilogue, p.epilogue_count), p.layout};
}

const ops::ConvWeights& DeviceWeights::conv(const ConvSpec& spec) const {
  auto it = convs_.find(spec.name);
  if (it == convs_.end()) throw Error(ErrorCode::InvalidArgument, "no device weights for " + spec.name);
  return it->second;
}

}  // namespace vkdps::net
