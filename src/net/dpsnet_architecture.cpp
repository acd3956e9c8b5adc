#include "net/dpsnet_architecture.hpp"

namespace vkdps::net {
namespace {

ConvSpec conv(std::string name, int in, int out, int kernel, int stride, int dilation, bool has_bias,
              Activation activation) {
  // DPSNet pads by the dilation for dilated convs and by (k-1)/2 otherwise.
  int padding = dilation > 1 ? dilation : (kernel - 1) / 2;
  return {std::move(name), in, out, kernel, stride, dilation, padding, has_bias, activation};
}

ConvSpec conv3d(std::string name, int in, int out, bool has_bias, Activation activation) {
  return {std::move(name), in, out, 3, 1, 1, 1, has_bias, activation, 3};
}

std::vector<BlockSpec> layer(const std::string& name, int blocks, int in, int out, int stride, int dilation) {
  std::vector<BlockSpec> result;
  for (int b = 0; b < blocks; ++b) {
    std::string prefix = "feature_extraction." + name + "." + std::to_string(b);
    int block_in = b == 0 ? in : out;
    int block_stride = b == 0 ? stride : 1;
    BlockSpec block;
    block.conv1 = conv(prefix + ".conv1.0.0", block_in, out, 3, block_stride, dilation, true, Activation::ReLU);
    block.conv2 = conv(prefix + ".conv2.0", out, out, 3, 1, dilation, true, Activation::None);
    if (b == 0 && (stride != 1 || in != out))
      block.downsample = conv(prefix + ".downsample.0", block_in, out, 1, block_stride, 1, true, Activation::None);
    result.push_back(block);
  }
  return result;
}

Architecture build() {
  constexpr Activation kReLU = Activation::ReLU, kNone = Activation::None;
  Architecture a;
  a.firstconv = {conv("feature_extraction.firstconv.0.0", 3, 32, 3, 2, 1, true, kReLU),
                 conv("feature_extraction.firstconv.2.0", 32, 32, 3, 1, 1, true, kReLU),
                 conv("feature_extraction.firstconv.4.0", 32, 32, 3, 1, 1, true, kReLU)};
  a.layer1 = layer("layer1", 3, 32, 32, 1, 1);
  a.layer2 = layer("layer2", 16, 32, 64, 2, 1);
  a.layer3 = layer("layer3", 3, 64, 128, 1, 1);
  a.layer4 = layer("layer4", 3, 128, 128, 1, 2);
  const int pools[4] = {32, 16, 8, 4};
  for (int i = 0; i < 4; ++i)
    a.branches[i] = {pools[i],
                     conv("feature_extraction.branch" + std::to_string(i + 1) + ".1.0", 128, 32, 1, 1, 1, true, kReLU)};
  a.lastconv0 = conv("feature_extraction.lastconv.0.0", 320, 128, 3, 1, 1, true, kReLU);
  a.lastconv2 = conv("feature_extraction.lastconv.2", 128, 32, 1, 1, 1, false, kNone);
  a.dres0 = {conv3d("dres0.0.0", 64, 32, true, kReLU), conv3d("dres0.2.0", 32, 32, true, kReLU)};
  for (int k = 0; k < 4; ++k) {
    std::string prefix = "dres" + std::to_string(k + 1);
    a.dres[k] = {conv3d(prefix + ".0.0", 32, 32, true, kReLU), conv3d(prefix + ".2.0", 32, 32, true, kNone)};
  }
  a.classify0 = conv3d("classify.0.0", 32, 32, true, kReLU);
  a.classify2 = conv3d("classify.2", 32, 1, false, kNone);
  const int channels[8] = {33, 128, 128, 128, 96, 64, 32, 1};
  const int dilations[7] = {1, 2, 4, 8, 16, 1, 1};
  for (int i = 0; i < 7; ++i)
    a.context[i] = conv("convs." + std::to_string(i) + ".0", channels[i], channels[i + 1], 3, 1, dilations[i], false,
                        Activation::LeakyReLU);
  return a;
}

}  // namespace

const Architecture& dpsnet_architecture() {
  static const Architecture arch = build();
  return arch;
}

int output_channels(const std::vector<BlockSpec>& layer) { return layer.back().conv2.out; }

std::vector<const ConvSpec*> all_convs(const Architecture& a) {
  std::vector<const ConvSpec*> convs;
  for (const auto& c : a.firstconv) convs.push_back(&c);
  for (const auto* layer : {&a.layer1, &a.layer2, &a.layer3, &a.layer4})
    for (const auto& block : *layer) {
      convs.push_back(&block.conv1);
      convs.push_back(&block.conv2);
      if (block.downsample) convs.push_back(&*block.downsample);
    }
  for (const auto& b : a.branches) convs.push_back(&b.conv);
  convs.push_back(&a.lastconv0);
  convs.push_back(&a.lastconv2);
  for (const auto& c : a.context) convs.push_back(&c);
  for (const auto& c : a.dres0) convs.push_back(&c);
  for (const auto& pair : a.dres)
    for (const auto& c : pair) convs.push_back(&c);
  convs.push_back(&a.classify0);
  convs.push_back(&a.classify2);
  return convs;
}

}  // namespace vkdps::net
