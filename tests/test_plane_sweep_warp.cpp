// Parity of plane_sweep_warp.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails (planar, and packed where the
// channels allow it), and with OpenCV's warpPerspective.
#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <cmath>

#include "gpu_test.hpp"
#include "ops/conv_common.hpp"
#include "ops/plane_sweep_warp.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct Pose {
  std::array<double, 9> R;
  std::array<double, 3> t;
};

Pose rotation_xyz(double ax, double ay, double az, std::array<double, 3> t) {
  Eigen::Matrix3d r =
      (Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Pose p;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) p.R[i * 3 + j] = r(i, j);
  p.t = t;
  return p;
}

std::array<double, 9> intrinsics(int h, int w) {
  return {0.9 * w, 0, (w - 1) / 2.0 + 0.3, 0, 0.9 * w, (h - 1) / 2.0 - 0.2, 0, 0, 1};
}

// A source camera other than the reference's: longer focal lengths (unequal in
// x and y) and a principal point some pixels away.
std::array<double, 9> source_intrinsics(int h, int w) {
  return {1.1 * w, 0, (w - 1) / 2.0 - 2.5, 0, 1.07 * w, (h - 1) / 2.0 + 1.5, 0, 0, 1};
}

// Smooth random map: a sum of low-frequency sinusoids, so bilinear sampling is well conditioned.
std::vector<float> smooth_map(int c, int h, int w, std::mt19937& rng) {
  std::uniform_real_distribution<float> dist(0.0f, 1.0f);
  std::vector<float> map(static_cast<size_t>(c) * h * w);
  for (int ch = 0; ch < c; ++ch) {
    float fx = 0.05f + 0.2f * dist(rng), fy = 0.05f + 0.2f * dist(rng), phase = 6.28f * dist(rng);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        map[(static_cast<size_t>(ch) * h + y) * w + x] =
            std::sin(fx * x + phase) * std::cos(fy * y - phase) + 0.3f * std::sin(0.7f * (fx + fy) * (x + y));
  }
  return map;
}

struct SweepCase {
  const char* name;
  int c, h, w, labels;
  float min_depth;
  double ax, ay, az, tx, ty, tz;
  int max_labels_per_dispatch;
  bool same_camera;  // the source shares the reference's intrinsics
};

class PlaneSweepTest : public GpuTest, public ::testing::WithParamInterface<SweepCase> {};

TEST_P(PlaneSweepTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(11);
  auto ref = random_values(static_cast<size_t>(c.c) * c.h * c.w, rng);
  auto src = smooth_map(c.c, c.h, c.w, rng);
  auto K_ref = intrinsics(c.h, c.w);
  auto K_src = c.same_camera ? K_ref : source_intrinsics(c.h, c.w);
  Pose pose = rotation_xyz(c.ax, c.ay, c.az, {c.tx, c.ty, c.tz});
  const size_t plane = static_cast<size_t>(c.h) * c.w;
  // With the reference features copied into each label, and without them (the source half
  // only, as the network builds its volume), in both layouts.
  for (bool with_reference : {true, false})
    for (auto layout : {ops::ChannelLayout::Planar, ops::ChannelLayout::Packed4}) {
      const int c_ref = with_reference ? c.c : 0;
      auto expected = reference::plane_sweep(with_reference ? ref.data() : nullptr, c_ref, src.data(), c.c, c.h, c.w,
                                             c.labels, c.min_depth, K_ref, K_src, pose.R, pose.t);
      const bool packed = layout == ops::ChannelLayout::Packed4;
      const bool whole_texels = c.c % 4 == 0;
      auto in_layout = [&](const std::vector<float>& v, int items, int channels) {
        return packed && whole_texels ? ops::pack_channels4(v, items, channels, plane) : v;
      };
      DeviceArray r = upload(in_layout(ref, 1, c.c)), s = upload(in_layout(src, 1, c.c)),
                  out = poisoned(expected.size());
      ops::PlaneSweepArgs args;
      if (with_reference) args.reference = r.span();
      args.source = s.span();
      args.output = out.span();
      args.layout = layout;
      args.c_ref = c_ref;
      args.c_src = c.c;
      args.h = c.h;
      args.w = c.w;
      args.labels = c.labels;
      args.min_depth = c.min_depth;
      args.first_label = 0;
      args.label_count = c.labels;
      args.geometry = ops::plane_sweep_geometry(K_ref, K_src, pose.R, pose.t);
      args.max_labels_per_dispatch = c.max_labels_per_dispatch;
      if (packed && !whole_texels) {
        EXPECT_THROW(run_ops([&](ops::OpContext& ctx) { ops::record_plane_sweep(ctx, args); }), Error);
        continue;
      }
      run_ops([&](ops::OpContext& ctx) { ops::record_plane_sweep(ctx, args); });
      EXPECT_TRUE(matches_reference(download(out), in_layout(expected, c.labels, c_ref + c.c),
                                    std::string("plane sweep ") + c.name + (packed ? " packed" : " planar") +
                                        (with_reference ? "" : ", source only")));
    }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, PlaneSweepTest,
    ::testing::Values(
        SweepCase{"32ch_31x41_L16", 32, 31, 41, 16, 0.5f, 0.03, -0.05, 0.02, 0.2, -0.05, 0.03, 0, false},
        SweepCase{"32ch_31x41_L16_same_camera", 32, 31, 41, 16, 0.5f, 0.03, -0.05, 0.02, 0.2, -0.05, 0.03, 0, true},
        SweepCase{"8ch_60x80_L64_chunked", 8, 60, 80, 64, 0.5f, -0.02, 0.04, 0.01, -0.15, 0.1, -0.1, 5, false},
        SweepCase{"3ch_17x23_L7_behind_camera", 3, 17, 23, 7, 0.2f, 0.4, 0.6, 0.1, 0.8, 0.5, -1.5, 0, false}),
    [](const auto& info) { return std::string(info.param.name); });

// The warp against OpenCV: for one label, the warped source channel must equal
// cv::warpPerspective with that plane's homography (WARP_INVERSE_MAP) wherever
// both sample inside the map. The homography is built here from the cameras
// alone, not from ops::plane_sweep_geometry: for the plane z = d of the
// reference camera, H = K_src (R + t n^T / d) K_ref^-1 with n = (0, 0, 1). The
// two views have different intrinsics. OpenCV interpolates with 5-bit
// fixed-point weights, hence the looser tolerance.
TEST_F(GpuTest, PlaneSweepMatchesOpenCvWarpPerspective) {
  std::mt19937 rng(21);
  const int h = 45, w = 61, labels = 12, label = 5;
  const float min_depth = 0.5f;
  auto src = smooth_map(1, h, w, rng);
  const auto K_ref = intrinsics(h, w), K_src = source_intrinsics(h, w);
  Pose pose = rotation_xyz(0.02, -0.03, 0.015, {0.12, -0.04, 0.05});
  DeviceArray s = upload(src), out = poisoned(static_cast<size_t>(labels) * h * w);
  ops::PlaneSweepArgs args;
  args.reference = s.span();
  args.source = s.span();
  args.output = out.span();
  args.c_ref = 0;
  args.c_src = 1;
  args.h = h;
  args.w = w;
  args.labels = labels;
  args.min_depth = min_depth;
  args.label_count = labels;
  args.geometry = ops::plane_sweep_geometry(K_ref, K_src, pose.R, pose.t);
  run_ops([&](ops::OpContext& ctx) { ops::record_plane_sweep(ctx, args); });
  auto volume = download(out);

  const double depth = labels * static_cast<double>(min_depth) / (label + 1e-16);
  const cv::Matx33d k_ref(K_ref.data()), k_src(K_src.data()), R(pose.R.data());
  const cv::Vec3d t(pose.t[0], pose.t[1], pose.t[2]), n(0, 0, 1);
  const cv::Matx33d H = k_src * (R + t * n.t() * (1.0 / depth)) * k_ref.inv();
  cv::Mat source(h, w, CV_32F, src.data()), warped;
  cv::warpPerspective(source, warped, cv::Mat(H), source.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                      cv::BORDER_CONSTANT, 0);
  int compared = 0;
  double max_err = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      cv::Vec3d p = H * cv::Vec3d(x, y, 1);
      double u = p[0] / p[2], v = p[1] / p[2];
      if (p[2] <= 1e-3 || u < 1 || u > w - 2 || v < 1 || v > h - 2) continue;  // both valid, away from the border
      max_err = std::max<double>(max_err, std::fabs(volume[label * h * w + y * w + x] - warped.at<float>(y, x)));
      ++compared;
    }
  std::printf("[error] plane sweep vs cv::warpPerspective: max %.3g over %d pixels\n", max_err, compared);
  EXPECT_GT(compared, h * w / 2);
  EXPECT_LT(max_err, 2e-2);
}

}  // namespace
}  // namespace vkdps::testing
