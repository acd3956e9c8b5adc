// What the conv2d and conv3d op tests share: a random layer uploaded in the
// shaders' packed layout, its reference epilogue, the layouts to run a shape
// with, and the Packed4 channel layout on the host.
#pragma once

#include <random>
#include <vector>

#include "gpu_test.hpp"
#include "ops/conv_common.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::testing {

// Random conv parameters of one layer, uploaded in the shaders' packed layout.
struct ConvLayer {
  std::vector<float> weights, bias, scale, shift;
  DeviceArray packed_weights, packed_epilogue;
  ops::ConvLayout layout = ops::ConvLayout::Direct;
  ops::ConvWeights device() const { return {packed_weights.span(), packed_epilogue.span(), layout}; }
};

ConvLayer make_layer(int in_c, int out_c, int taps, bool with_bias, bool with_bn, std::mt19937& rng,
                     ops::ConvLayout layout = ops::ConvLayout::Direct);

reference::Epilogue reference_epilogue(const ConvLayer& layer, ops::Activation act, const float* residual);

// " [winograd]", " [winograd oc lanes]", " [winograd 4x4 oc lanes]" or " [direct]", for a check's description.
const char* layout_name(ops::ConvLayout layout);

// The Winograd layouts devices are given: Winograd2x2 (the kernels chosen for GPUs) and,
// where the device has the subgroups it needs, WinogradOcLanes4x4 (the kernel chosen for CPU
// devices), so that both are tested on lavapipe whichever the device would pick.
std::vector<ops::ConvLayout> winograd_layouts();

// The layouts a conv test runs with: always Direct, and where the shape allows Winograd,
// winograd_layouts() and WinogradOcLanes (F(2x2) in the oc-lanes kernel: measured, not
// chosen, so only the shape tests run it); also where the choice is Direct for few output
// channels, so that their masking is tested too.
std::vector<ops::ConvLayout> layouts_to_test(bool winograd_possible);

// Planar [n][c][h][w] to Packed4 [n][c / 4][h][w][4].
std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w);

}  // namespace vkdps::testing
