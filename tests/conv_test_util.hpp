// What the conv2d and conv3d op tests share: a random layer uploaded in the
// shaders' packed layout, its reference epilogue, the layouts to run a shape
// with, and the Packed4 channel layout on the host.
#pragma once

#include <random>
#include <string>
#include <vector>

#include "gpu_test.hpp"
#include "ops/conv_common.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::testing {

// Random conv parameters of one layer, uploaded in the shaders' packed layout.
struct ConvLayer {
  std::vector<float> weights, bias, scale, shift;
  DeviceArray packed_weights, packed_epilogue;
  ops::ConvKernel kernel;
  ops::ConvWeights device() const { return {packed_weights.span(), packed_epilogue.span(), kernel}; }
};

ConvLayer make_layer(int in_c, int out_c, int taps, bool with_bias, bool with_bn, std::mt19937& rng,
                     ops::ConvKernel kernel = {});

reference::Epilogue reference_epilogue(const ConvLayer& layer, ops::Activation act, const float* residual);

// " [winograd-2x2]", " [oc-lanes-4x4 weights-first]", ...: a kernel, for a check's description.
std::string kernel_label(const ops::ConvKernel& kernel);

// The Winograd kernels devices are given: Winograd2x2 (the kernels chosen for GPUs) and,
// where the device has the subgroups it needs, F(4x4) in the oc-lanes kernel in the variant the
// table gives this lavapipe (its weight fetches: next to each point's multiply-adds, or all
// first), so that both kernels are tested on lavapipe whichever the device would pick. With
// VKDPS_TEST_CONV_KERNELS=defaults, only the one the kernel table gives this device's 2D (or
// 3D) convs; with VKDPS_TEST_CONV_KERNELS=direct, none.
std::vector<ops::ConvKernel> winograd_kernels(bool is_3d);

// The kernels a conv test runs with: always Direct, and where the shape allows Winograd,
// winograd_kernels(), the other F(4x4) variant, and F(2x2) in the oc-lanes kernel (candidates,
// not this device's defaults: the tests of layout and residual combinations leave them out, as
// their weight fetches and tiles do not depend on those); also where the choice is Direct for
// few output channels, so that their masking is tested too. With VKDPS_TEST_CONV_KERNELS set,
// Direct and winograd_kernels() alone.
std::vector<ops::ConvKernel> kernels_to_test(bool winograd_possible, bool is_3d);

// Planar [n][c][h][w] to Packed4 [n][c / 4][h][w][4].
std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w);

}  // namespace vkdps::testing
