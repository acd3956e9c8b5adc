// DPSNet's convolution weights packed into the shaders' layout and uploaded
// once into one device buffer; any number of forwards (and engines on the
// same context) read them.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "net/conv_tuning.hpp"
#include "net/dpsnet_architecture.hpp"
#include "ops/conv_kernels.hpp"
#include "runtime/gpu_context.hpp"
#include "weights/weights_file.hpp"

namespace vkdps::net {

// A conv whose first 32 input channels are the reference features, which do not
// change along the label axis (dres0's first conv3d, context layer 0): its
// reference part is a 2D conv computed once per forward, added before the
// activation of the per-label part, which convolves only the other channels.
//  - dres0.0: `reference` is 32 -> 96 3x3, three 32-channel maps: the kernel
//    summed over its 3 depth taps (interior labels), over taps 1-2 (label 0,
//    whose tap 0 reads the zero padding) and over taps 0-1 (the last label);
//    no bias: the (batch-norm folded) bias stays with `per_label` (3D 32 -> 32).
//  - convs.0: `reference` is 32 -> 128, `per_label` the cost slice's 1 -> 128.
struct SplitConv {
  ops::ConvWeights reference;
  ops::ConvWeights per_label;
};

// One conv the device weights hold, as the kernel table and the tuner see it: the weights'
// name, which part of a split conv it is, the problem, and its input map's scale (1/2 or 1/4
// of the image) and items per forward (images or labels) for timing it.
struct PlannedConv {
  enum class Part { Whole, Reference, PerLabel };
  const ConvSpec* spec = nullptr;
  Part part = Part::Whole;
  ops::ConvProblem problem;
  int scale = 4;
  bool per_label = false;  // runs once per label (else once per image)
};

// Every conv of DPSNet's device weights, split convs as their two parts.
std::vector<PlannedConv> dpsnet_conv_plan();

class DeviceWeights {
 public:
  // Validates `file` against DPSNet's schema first; throws InvalidInput on mismatch. Each
  // conv is packed for the kernel `choice` gives it (the tuned or default kernel of the
  // device, net/conv_tuning.hpp); the network tests also run lavapipe with the GPUs' choice.
  DeviceWeights(GpuContext& gpu, const WeightsFile& file);
  DeviceWeights(GpuContext& gpu, const WeightsFile& file, const ConvKernelChoice& choice);

  // Any conv but the two split ones.
  const ops::ConvWeights& conv(const ConvSpec& spec) const;
  // dres0[0] or context[0].
  const SplitConv& split(const ConvSpec& spec) const;

 private:
  vk::Buffer buffer_;
  std::map<std::string, ops::ConvWeights> convs_;
  std::map<std::string, SplitConv> splits_;
};

}  // namespace vkdps::net
