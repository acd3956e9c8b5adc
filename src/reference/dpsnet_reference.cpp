#include "reference/dpsnet_reference.hpp"

#include <algorithm>

#include "net/dpsnet_architecture.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::reference {
namespace {

using net::ConvSpec;

class Convs {
 public:
  explicit Convs(const WeightsFile& w) : w_(w) {}

  std::vector<float> conv2d(const ConvSpec& s, const std::vector<float>& x, int n, int h, int w,
                            const float* residual = nullptr) const {
    return reference::conv2d(x.data(), n, s.in, h, w, weight(s), s.out, s.kernel, s.stride, s.dilation, s.padding,
                             epilogue(s, residual));
  }

  std::vector<float> conv3d(const ConvSpec& s, const std::vector<float>& x, int d, int h, int w,
                            const float* residual = nullptr) const {
    return reference::conv3d(x.data(), d, s.in, h, w, weight(s), s.out, epilogue(s, residual));
  }

 private:
  const float* weight(const ConvSpec& s) const { return w_.tensor(s.name + ".weight").values.data(); }
  Epilogue epilogue(const ConvSpec& s, const float* residual) const {
    Epilogue e;
    e.bias = s.has_bias ? w_.tensor(s.name + ".bias").values.data() : nullptr;
    e.activation = s.activation;
    e.residual = residual;
    return e;
  }

  const WeightsFile& w_;
};

std::vector<float> run_layer(const Convs& convs, const std::vector<net::BlockSpec>& blocks, std::vector<float> x,
                             int& h, int& w) {
  for (const auto& block : blocks) {
    const int in_h = h, in_w = w;
    h = (in_h + 2 * block.conv1.padding - block.conv1.dilation * 2 - 1) / block.conv1.stride + 1;
    w = (in_w + 2 * block.conv1.padding - block.conv1.dilation * 2 - 1) / block.conv1.stride + 1;
    std::vector<float> shortcut = block.downsample ? convs.conv2d(*block.downsample, x, 1, in_h, in_w) : x;
    auto tmp = convs.conv2d(block.conv1, x, 1, in_h, in_w);
    x = convs.conv2d(block.conv2, tmp, 1, h, w, shortcut.data());
  }
  return x;
}

std::vector<float> extract_features(const Convs& convs, const net::ViewInput& view) {
  const auto& arch = net::dpsnet_architecture();
  auto x = net::normalize_image(view);
  int h = view.height, w = view.width;
  x = convs.conv2d(arch.firstconv[0], x, 1, h, w);
  h = net::half_size(h);
  w = net::half_size(w);
  x = convs.conv2d(arch.firstconv[1], x, 1, h, w);
  x = convs.conv2d(arch.firstconv[2], x, 1, h, w);
  x = run_layer(convs, arch.layer1, x, h, w);
  auto layer2 = run_layer(convs, arch.layer2, x, h, w);
  auto layer3 = run_layer(convs, arch.layer3, layer2, h, w);
  auto layer4 = run_layer(convs, arch.layer4, layer3, h, w);
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<float> cat;
  cat.reserve(arch.lastconv0.in * plane);
  cat.insert(cat.end(), layer2.begin(), layer2.end());
  cat.insert(cat.end(), layer4.begin(), layer4.end());
  for (int b = static_cast<int>(arch.branches.size()) - 1; b >= 0; --b) {  // branch4, branch3, branch2, branch1
    const auto& br = arch.branches[b];
    auto pooled = avgpool2d(layer4.data(), br.conv.in, h, w, br.pool);
    auto y = convs.conv2d(br.conv, pooled, 1, h / br.pool, w / br.pool);
    auto up = upsample_bilinear(y.data(), br.conv.out, h / br.pool, w / br.pool, h, w);
    cat.insert(cat.end(), up.begin(), up.end());
  }
  auto last = convs.conv2d(arch.lastconv0, cat, 1, h, w);
  return convs.conv2d(arch.lastconv2, last, 1, h, w);
}

// Source view j's features warped onto the planes of every label, after the
// reference features: labels x 2 x kFeatureChannels x h x w.
std::vector<float> cost_volume(const std::vector<std::vector<float>>& features, const net::DpsnetInput& input, size_t j,
                               int h, int w) {
  constexpr int kF = net::Architecture::kFeatureChannels;
  const auto rel = net::relative_pose(input.reference.pose, input.sources[j].pose);
  return plane_sweep(features[0].data(), kF, features[j + 1].data(), kF, h, w, input.labels, input.min_depth,
                     net::feature_intrinsics(input.reference.K), net::feature_intrinsics(input.sources[j].K), rel.R,
                     rel.t);
}

// dres0 .. classify on one view's cost volume: labels x h x w.
std::vector<float> network_3d(const Convs& convs, const std::vector<float>& volume, int L, int h, int w) {
  const auto& arch = net::dpsnet_architecture();
  auto a = convs.conv3d(arch.dres0[0], volume, L, h, w);
  auto c = convs.conv3d(arch.dres0[1], a, L, h, w);
  for (const auto& pair : arch.dres) {
    auto tmp = convs.conv3d(pair[0], c, L, h, w);
    c = convs.conv3d(pair[1], tmp, L, h, w, c.data());
  }
  auto tmp = convs.conv3d(arch.classify0, c, L, h, w);
  return convs.conv3d(arch.classify2, tmp, L, h, w);
}

// The context network on each label's [reference features | cost slice], the
// slice added after the last layer: the refined volume, labels x h x w.
std::vector<float> context_network(const Convs& convs, const std::vector<float>& reference_features,
                                   const std::vector<float>& cost, int L, int h, int w) {
  const auto& arch = net::dpsnet_architecture();
  const size_t plane = static_cast<size_t>(h) * w, last = arch.context.size() - 1;
  std::vector<float> refined(L * plane);
  for (int l = 0; l < L; ++l) {
    std::vector<float> x(arch.context[0].in * plane);
    std::copy(reference_features.begin(), reference_features.end(), x.begin());
    std::copy(cost.begin() + l * plane, cost.begin() + (l + 1) * plane, x.begin() + reference_features.size());
    for (size_t i = 0; i < last; ++i) x = convs.conv2d(arch.context[i], x, 1, h, w);
    auto r = convs.conv2d(arch.context[last], x, 1, h, w, cost.data() + l * plane);
    std::copy(r.begin(), r.end(), refined.begin() + l * plane);
  }
  return refined;
}

// Depth from the refined volume, the initial depth from the cost volume.
void regression(DpsnetReferenceOutputs& out, const net::DpsnetInput& input) {
  const int L = input.labels, h = out.feature_height, w = out.feature_width;
  const int H = input.reference.height, W = input.reference.width;
  out.depth = depth_regression(out.refined.data(), L, h, w, H, W, input.min_depth);
  out.initial_depth = depth_regression(out.cost.data(), L, h, w, H, W, input.min_depth);
}

}  // namespace

DpsnetReferenceOutputs dpsnet_forward(const WeightsFile& weights, const net::DpsnetInput& input) {
  net::validate_input(input);
  Convs convs(weights);
  DpsnetReferenceOutputs out;
  const int h = net::feature_size(input.reference.height), w = net::feature_size(input.reference.width);
  const int L = input.labels;
  out.feature_height = h;
  out.feature_width = w;
  out.features.push_back(extract_features(convs, input.reference));
  for (const auto& s : input.sources) out.features.push_back(extract_features(convs, s));

  out.cost.assign(L * static_cast<size_t>(h) * w, 0.0f);
  for (size_t j = 0; j < input.sources.size(); ++j) {
    auto cost_j = network_3d(convs, cost_volume(out.features, input, j, h, w), L, h, w);
    for (size_t i = 0; i < cost_j.size(); ++i) out.cost[i] += cost_j[i] / static_cast<float>(input.sources.size());
  }
  out.refined = context_network(convs, out.features[0], out.cost, L, h, w);
  regression(out, input);
  return out;
}

}  // namespace vkdps::reference
