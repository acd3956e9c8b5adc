// Which kernel runs each conv, stated in one place: a table of candidate kernels per conv
// shape and device class, the first of each row the default. Each default is the kernel that
// runs fastest on its device class once the first forward's compile time is weighed against
// the steady-state gain (bench/README.md); `vkdps tune` times the candidates on the
// user's own device and keeps the winners (net/conv_tuning.hpp). The geometry rules the
// kernels share (strips, output-channel blocks per invocation) are here too.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "ops/conv_common.hpp"

namespace vkdps::vk {
class Device;
}

namespace vkdps::ops {

// A conv as the kernel table sees it: what decides which kernels can run it and how fast.
struct ConvProblem {
  int in_channels = 0, out_channels = 0;
  int kernel = 3, stride = 1, dilation = 1;
  bool is_3d = false;  // 3x3x3 over labels x h x w (kernel, stride and dilation 3, 1, 1)
  bool operator==(const ConvProblem&) const = default;
};

// "2d 128->128 k3 s1 d2", "3d 32->32": the key of a problem in the tuning cache and in reports.
std::string problem_name(const ConvProblem& problem);

// The classes of device the table has rows for. lavapipe's rows also depend on its subgroup
// size (its vector width): 8 or 16 lanes.
enum class ConvDeviceClass : uint32_t {
  Gpu = 0,             // any device but lavapipe with 8- or 16-lane shuffles
  LavapipeMesa22 = 1,  // Mesa 22 and older
  LavapipeLater = 2,   // Mesa 23 and later, whose code generation favours other kernels
};

struct ConvDevice {
  ConvDeviceClass device_class = ConvDeviceClass::Gpu;
  uint32_t subgroup = 0;
};

ConvDevice conv_device(const vk::Device& device);

// The kernels the table lists for `problem` on `device`, the default first. Each can run the
// problem; a kernel's layout decides how its weights are packed (pack_conv).
std::vector<ConvKernel> conv_candidates(const ConvProblem& problem, const ConvDevice& device);
ConvKernel default_conv_kernel(const ConvProblem& problem, const ConvDevice& device);

// "direct", "winograd-2x2", "oc-lanes-2x2", "oc-lanes-4x4", "oc-lanes-4x4 weights-first", ...
std::string kernel_name(const ConvKernel& kernel);
std::optional<ConvKernel> parse_kernel_name(const std::string& name);

// 2x2 Winograd tiles per invocation along x (2 to 5) for a map `out_w` wide at a dilation:
// the strip length of conv2d_winograd.comp and conv3d_winograd.comp.
int winograd_strip_tiles(int out_w, int dilation);

// Blocks of 8 output channels per invocation of the pixel-lane Winograd shaders (OC_BLOCKS).
int winograd_blocks_per_invocation(int in_channels, int oc_blocks);

// Blocks of `subgroup` output channels per lane of winograd_oc_lanes.comp (its OC_BLOCKS).
int oc_lanes_blocks_per_lane(int padded_out_channels, uint32_t subgroup);

}  // namespace vkdps::ops
