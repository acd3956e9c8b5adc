#include "ops/conv_kernels.hpp"

#include "ops/winograd_oc_lanes.hpp"
#include "vk/device.hpp"
#include "vk/lavapipe_settings.hpp"

namespace vkdps::ops {
namespace {

constexpr ConvKernel kDirect{ConvLayout::Direct};
constexpr ConvKernel kWinograd2x2{ConvLayout::Winograd2x2};
constexpr ConvKernel kOcLanes2x2{ConvLayout::WinogradOcLanes};
constexpr ConvKernel kOcLanes2x2WeightsFirst{ConvLayout::WinogradOcLanes, true};
constexpr ConvKernel kOcLanes4x4{ConvLayout::WinogradOcLanes4x4};
constexpr ConvKernel kOcLanes4x4WeightsFirst{ConvLayout::WinogradOcLanes4x4, true};

// The Winograd kernels take 3x3 (3x3x3) stride-1 convs. Convs of at most 4 output channels
// (context6 32 -> 1, classify) stay direct: the direct kernel's 4-channel tile wastes no lanes,
// while a Winograd kernel's 8-channel block would compute mostly padding.
bool winograd_possible(const ConvProblem& p) { return p.kernel == 3 && p.stride == 1 && p.out_channels > 4; }

// The direct 3D kernel writes planar outputs only; the network's 3D convs write packed ones.
bool direct_possible(const ConvProblem& p) { return !p.is_3d || !winograd_possible(p); }

}  // namespace

std::string problem_name(const ConvProblem& p) {
  std::string name =
      std::string(p.is_3d ? "3d " : "2d ") + std::to_string(p.in_channels) + "->" + std::to_string(p.out_channels);
  if (!p.is_3d)
    name += " k" + std::to_string(p.kernel) + " s" + std::to_string(p.stride) + " d" + std::to_string(p.dilation);
  return name;
}

ConvDevice conv_device(const vk::Device& device) {
  const vk::PhysicalDeviceInfo& info = device.info();
  const int mesa = vk::lavapipe_mesa_major(info.driver_id, info.driver_info);
  if (mesa == 0 || !winograd_oc_lanes_supported(device)) return {ConvDeviceClass::Gpu, device.subgroup_size()};
  return {mesa <= 22 ? ConvDeviceClass::LavapipeMesa22 : ConvDeviceClass::LavapipeLater, device.subgroup_size()};
}

// The table. Each row lists the kernels worth timing on that device class, the default first.
//  - GPUs: Winograd F(2x2) with lanes over pixels (conv2d_winograd.comp, conv3d_winograd.comp),
//    then direct (bench/gpu_check.sh times both on a GPU).
//  - lavapipe: the oc-lanes kernel (lanes over output channels), where the input has whole
//    texels of 4 channels; a 1-channel input (context layer 0's per-label part) runs direct,
//    since its planar input would be an oc-lanes pipeline of its own for 1/33 of the layer.
//    Under Mesa 22, F(4x4) fetching each Winograd point's weights next to its multiply-adds,
//    the fastest there at both widths; under later Mesa at 8 lanes, F(4x4) fetching all points'
//    weights first, which that code generation runs faster; under later Mesa at 16 lanes,
//    where LLVM compiles an oc-lanes pipeline far longer and still runs it slower, direct
//    convolution for 2D convs and the pixel-lane F(2x2) for 3D ones (bench/README.md).
std::vector<ConvKernel> conv_candidates(const ConvProblem& p, const ConvDevice& device) {
  if (!winograd_possible(p)) return {kDirect};
  std::vector<ConvKernel> row;
  auto add = [&](ConvKernel k) {
    if (k.layout != ConvLayout::Direct || direct_possible(p)) row.push_back(k);
  };
  if (device.device_class == ConvDeviceClass::Gpu) {
    add(kWinograd2x2);
    add(kDirect);
    return row;
  }
  if (p.in_channels % 4 != 0) {
    add(kDirect);
    add(kWinograd2x2);
    return row;
  }
  const bool later = device.device_class == ConvDeviceClass::LavapipeLater;
  if (later && device.subgroup >= 16) {
    add(kDirect);
    add(kWinograd2x2);
    return row;
  }
  if (later) {
    add(kOcLanes4x4WeightsFirst);
    add(kOcLanes4x4);
    add(kOcLanes2x2WeightsFirst);
  } else {
    add(kOcLanes4x4);
    add(kOcLanes4x4WeightsFirst);
    add(kOcLanes2x2);
  }
  add(kWinograd2x2);
  add(kDirect);
  return row;
}

ConvKernel default_conv_kernel(const ConvProblem& problem, const ConvDevice& device) {
  return conv_candidates(problem, device).front();
}

std::string kernel_name(const ConvKernel& k) {
  std::string name;
  switch (k.layout) {
    case ConvLayout::Direct:
      name = "direct";
      break;
    case ConvLayout::Winograd2x2:
      name = "winograd-2x2";
      break;
    case ConvLayout::WinogradOcLanes:
      name = "oc-lanes-2x2";
      break;
    case ConvLayout::WinogradOcLanes4x4:
      name = "oc-lanes-4x4";
      break;
  }
  return k.weights_first ? name + " weights-first" : name;
}

std::optional<ConvKernel> parse_kernel_name(const std::string& name) {
  for (ConvLayout layout :
       {ConvLayout::Direct, ConvLayout::Winograd2x2, ConvLayout::WinogradOcLanes, ConvLayout::WinogradOcLanes4x4})
    for (bool first : {false, true}) {
      const ConvKernel kernel{layout, first};
      if ((!first || is_oc_lanes_layout(layout)) && kernel_name(kernel) == name) return kernel;
    }
  return std::nullopt;
}

// A strip of T tiles covers 2T outputs of one residue class of x mod d; a class of n outputs
// takes ceil(n / 2T) strips, so wide dilations waste part of the last strip (d = 16 on an
// 80-pixel row: 5 outputs per class). A strip costs about 2 + T tiles' time (its weight fetches
// are shared by its tiles). T runs from 2 to 5: a 1-tile strip pays its weight fetches for one
// tile, and the accumulators of more than 5 tiles overflow what LLVM keeps close on lavapipe
// (bench/README.md). Take the T with the least strips * (2 + T), the larger on ties.
int winograd_strip_tiles(int out_w, int dilation) {
  const int per_class = (out_w + dilation - 1) / dilation;
  int best = 0, best_cost = 0;
  for (int t = 5; t >= 2; --t) {
    const int cost = (per_class + 2 * t - 1) / (2 * t) * (2 + t);
    if (best == 0 || cost < best_cost) best = t, best_cost = cost;
  }
  return best;
}

// Two blocks for convs of at least 96 input channels whose blocks pair up, so that each input
// fetch and transform serves 16 output channels, else 1: narrower convs gain too little to pay
// for the longer LLVM compile of a two-block variant, and four blocks run slower on lavapipe
// (bench/README.md).
int winograd_blocks_per_invocation(int in_channels, int oc_blocks) {
  return in_channels >= 96 && oc_blocks % 2 == 0 ? 2 : 1;
}

// Two blocks where they pair up: each broadcast input value then feeds two multiply-adds.
int oc_lanes_blocks_per_lane(int padded_out_channels, uint32_t subgroup) {
  return (padded_out_channels / static_cast<int>(subgroup)) % 2 == 0 ? 2 : 1;
}

}  // namespace vkdps::ops
