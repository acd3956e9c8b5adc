#include "reference/classic_reference.hpp"

#include <algorithm>

#include "reference/reference_ops.hpp"

namespace vkdps::reference {

std::vector<float> classic_forward(const net::DpsnetInput& input, const net::ClassicOptions& options) {
  const int H = input.reference.height, W = input.reference.width;
  const int h = std::max(1, H / options.downscale), w = std::max(1, W / options.downscale);
  const double sx = static_cast<double>(w) / W, sy = static_cast<double>(h) / H;
  const int L = input.labels, views = static_cast<int>(input.sources.size());
  const size_t plane = static_cast<size_t>(h) * w;

  const std::vector<float> guide = net::classic_grey_levels(input.reference, w, h);
  // ZNCC reads intensities offset by +1, so that a warped 0 means "outside the source".
  auto offset = [](std::vector<float> v) {
    for (auto& x : v) x += 1.0f;
    return v;
  };
  const std::vector<float> reference = offset(guide);
  const auto K_ref = scale_intrinsics(input.reference.K, sx, sy);
  std::vector<float> cost(L * plane, 0.0f);
  for (int j = 0; j < views; ++j) {
    const auto& source_view = input.sources[j];
    const std::vector<float> source = offset(net::classic_grey_levels(source_view, w, h));
    const auto rel = net::relative_pose(input.reference.pose, source_view.pose);
    const auto warped = plane_sweep(source.data(), 0, source.data(), 1, h, w, L, input.min_depth, K_ref,
                                    scale_intrinsics(source_view.K, sx, sy), rel.R, rel.t);
    const auto view_cost = zncc_cost(reference.data(), warped.data(), L, h, w, options.zncc_radius);
    for (size_t i = 0; i < cost.size(); ++i) cost[i] += view_cost[i] / views;
  }
  const auto filtered = guided_filter(cost.data(), L, guide.data(), h, w, options.filter_radius, options.filter_eps);
  // The classic method's depth is the parabola-refined peak label (ClassicStereo).
  return depth_regression(filtered.data(), L, h, w, H, W, input.min_depth, -options.sharpness, nullptr, true);
}

}  // namespace vkdps::reference
