// DPSNet's layers as data: every convolution with its weight name, channels,
// kernel, stride, dilation, padding and activation, exactly as the released
// model has them (see docs/dpsnet.md). The Vulkan network, the CPU reference
// network and the weights schema all walk this one description, so they
// cannot disagree about the architecture.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "ops/activation.hpp"

namespace vkdps::net {

using ops::Activation;

struct ConvSpec {
  std::string name;  // weight tensor prefix: "<name>.weight" and, when has_bias, "<name>.bias"
  int in = 0, out = 0, kernel = 3, stride = 1, dilation = 1, padding = 1;
  bool has_bias = true;  // true where a folded batch norm follows the conv
  // Applied to conv + bias; a residual the forward adds to a conv's output
  // comes after it (see BlockSpec, Architecture::dres and context).
  Activation activation = Activation::None;
  int spatial_dims = 2;  // 2: weights [out][in][k][k]; 3: [out][in][k][k][k] over labels, h, w
};

// PSMNet-style BasicBlock: out = conv2(ReLU(conv1(x))) + (downsample(x) or x), no ReLU after the add.
struct BlockSpec {
  ConvSpec conv1, conv2;
  std::optional<ConvSpec> downsample;
};

struct BranchSpec {
  int pool = 0;   // average pooling kernel = stride
  ConvSpec conv;  // 1x1 128 -> 32, followed by ReLU
};

struct Architecture {
  static constexpr int kFeatureChannels = 32;
  std::array<ConvSpec, 3> firstconv;  // each followed by ReLU
  std::vector<BlockSpec> layer1, layer2, layer3, layer4;
  // Order of the lastconv concatenation after layer2 and layer4: branch4, branch3, branch2, branch1.
  std::array<BranchSpec, 4> branches;           // branch1..branch4 (pools 32, 16, 8, 4)
  ConvSpec lastconv0;                           // 320 -> 128, ReLU
  ConvSpec lastconv2;                           // 1x1 128 -> 32, no BN, no activation
  std::array<ConvSpec, 2> dres0;                // 64 -> 32 -> 32, each followed by ReLU
  std::array<std::array<ConvSpec, 2>, 4> dres;  // dres1..4: c = conv_b(ReLU(conv_a(c))) + c
  ConvSpec classify0;                           // 32 -> 32, ReLU
  ConvSpec classify2;                           // 32 -> 1, no BN
  // Each followed by LeakyReLU(0.1); the cost slice is added after the last one's.
  std::array<ConvSpec, 7> context;
};

const Architecture& dpsnet_architecture();

// A layer's output channels: its last block's.
int output_channels(const std::vector<BlockSpec>& layer);

// Every ConvSpec of the architecture in the order DPSNet's modules register
// their parameters, which is the checkpoint's and the weights file's order:
// feature extraction, the context network, then the 3D network.
std::vector<const ConvSpec*> all_convs(const Architecture& arch);

}  // namespace vkdps::net
