// The classical plane sweep's ops against their CPU references: ZNCC cost,
// box filter (also against OpenCV) and the guided filter.
#include <opencv2/imgproc.hpp>

#include "gpu_test.hpp"
#include "ops/box_filter.hpp"
#include "ops/guided_filter.hpp"
#include "ops/zncc_cost.hpp"
#include "net/classic_stereo.hpp"
#include "reference/classic_reference.hpp"
#include "reference/comparison.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct FilterCase {
  int planes, h, w, radius;
};

class ZnccTest : public GpuTest, public ::testing::WithParamInterface<FilterCase> {};

TEST_P(ZnccTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(17);
  const size_t plane = static_cast<size_t>(c.h) * c.w;
  auto ref = random_values(plane, rng, 1.0f, 2.0f);
  auto warped = random_values(c.planes * plane, rng, 1.0f, 2.0f);
  // Some samples outside the source image (exact 0), and a correlated label.
  for (size_t i = 0; i < warped.size(); i += 7) warped[i] = 0.0f;
  for (size_t i = 0; i < plane; ++i) warped[i] = 0.5f * ref[i] + 0.7f;
  auto expected = reference::zncc_cost(ref.data(), warped.data(), c.planes, c.h, c.w, c.radius);
  DeviceArray r = upload(ref), wv = upload(warped), cost = poisoned(expected.size());
  ops::ZnccCostArgs args{r.span(), wv.span(), cost.span(), c.h, c.w, c.planes, c.radius, false, 1.0f};
  run_ops([&](ops::OpContext& ctx) { ops::record_zncc_cost(ctx, args); });
  auto got = download(cost);
  EXPECT_TRUE(matches_reference(got, expected, "zncc cost r" + std::to_string(c.radius)));
  EXPECT_NEAR(got[plane / 2], 0.0f, 1e-3) << "a linearly related window must have cost 1 - ZNCC = 0";
}

INSTANTIATE_TEST_SUITE_P(Shapes, ZnccTest,
                         ::testing::Values(FilterCase{3, 17, 23, 2}, FilterCase{5, 40, 31, 5},
                                           FilterCase{1, 9, 70, 3}));

TEST_F(GpuTest, ZnccCostAccumulatesOverViews) {
  std::mt19937 rng(18);
  const int h = 21, w = 19, planes = 4, radius = 3;
  const size_t n = static_cast<size_t>(planes) * h * w;
  auto ref = random_values(h * w, rng, 1.0f, 2.0f);
  auto w1 = random_values(n, rng, 1.0f, 2.0f), w2 = random_values(n, rng, 1.0f, 2.0f);
  auto c1 = reference::zncc_cost(ref.data(), w1.data(), planes, h, w, radius);
  auto c2 = reference::zncc_cost(ref.data(), w2.data(), planes, h, w, radius);
  std::vector<float> expected(n);
  for (size_t i = 0; i < n; ++i) expected[i] = 0.5f * (c1[i] + c2[i]);
  DeviceArray r = upload(ref), a = upload(w1), b = upload(w2), cost = poisoned(n);
  run_ops([&](ops::OpContext& ctx) {
    ops::record_zncc_cost(ctx, {r.span(), a.span(), cost.span(), h, w, planes, radius, false, 0.5f});
    ops::record_zncc_cost(ctx, {r.span(), b.span(), cost.span(), h, w, planes, radius, true, 0.5f});
  });
  EXPECT_TRUE(matches_reference(download(cost), expected, "zncc cost mean of two views"));
}

class BoxFilterTest : public GpuTest, public ::testing::WithParamInterface<FilterCase> {};

TEST_P(BoxFilterTest, MatchesReferenceAndOpenCv) {
  const auto& c = GetParam();
  std::mt19937 rng(19);
  const size_t n = static_cast<size_t>(c.planes) * c.h * c.w;
  auto input = random_values(n, rng);
  auto expected = reference::box_filter(input.data(), c.planes, c.h, c.w, c.radius);
  DeviceArray in = upload(input), out = poisoned(n), scratch = poisoned(n);
  run_ops([&](ops::OpContext& ctx) {
    ops::record_box_filter(ctx, in.span(), out.span(), scratch.span(), c.planes, c.h, c.w, c.radius);
  });
  auto got = download(out);
  EXPECT_TRUE(matches_reference(got, expected, "box filter r" + std::to_string(c.radius)));
  // Away from the border the window is whole, where OpenCV's box mean is the same thing.
  cv::Mat first(c.h, c.w, CV_32F, input.data()), cv_mean;
  cv::boxFilter(first, cv_mean, CV_32F, cv::Size(2 * c.radius + 1, 2 * c.radius + 1));
  double max_err = 0;
  for (int y = c.radius; y < c.h - c.radius; ++y)
    for (int x = c.radius; x < c.w - c.radius; ++x)
      max_err = std::max<double>(max_err, std::fabs(got[y * c.w + x] - cv_mean.at<float>(y, x)));
  std::printf("[error] box filter vs cv::boxFilter (interior): %.3g\n", max_err);
  EXPECT_LT(max_err, 1e-5);
}

INSTANTIATE_TEST_SUITE_P(Shapes, BoxFilterTest,
                         ::testing::Values(FilterCase{2, 37, 41, 4}, FilterCase{3, 64, 80, 15},
                                           FilterCase{1, 33, 35, 1}));

class GuidedFilterTest : public GpuTest, public ::testing::WithParamInterface<FilterCase> {};

TEST_P(GuidedFilterTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(20);
  const size_t plane = static_cast<size_t>(c.h) * c.w, n = c.planes * plane;
  const float eps = 1e-2f;
  auto guide = random_values(plane, rng, 0.0f, 1.0f);
  auto p = random_values(n, rng, 0.0f, 2.0f);
  auto expected = reference::guided_filter(p.data(), c.planes, guide.data(), c.h, c.w, c.radius, eps);
  // Guide statistics, as the classic pipeline prepares them: [I][mean I][var I].
  std::vector<float> ii(plane);
  for (size_t i = 0; i < plane; ++i) ii[i] = guide[i] * guide[i];
  auto mean_i = reference::box_filter(guide.data(), 1, c.h, c.w, c.radius);
  auto mean_ii = reference::box_filter(ii.data(), 1, c.h, c.w, c.radius);
  std::vector<float> stats = guide;
  stats.insert(stats.end(), mean_i.begin(), mean_i.end());
  for (size_t i = 0; i < plane; ++i) stats.push_back(mean_ii[i] - mean_i[i] * mean_i[i]);
  DeviceArray pd = upload(p), st = upload(stats), mp = poisoned(n), mip = poisoned(n), a = poisoned(n), b = poisoned(n),
              scratch = poisoned(n), q = poisoned(n);
  const ops::DeviceSpan guide_span = st.span().sub(0, plane);
  run_ops([&](ops::OpContext& ctx) {
    ops::record_box_filter(ctx, pd.span(), mp.span(), scratch.span(), c.planes, c.h, c.w, c.radius);
    ops::record_box_filter(ctx, pd.span(), mip.span(), scratch.span(), c.planes, c.h, c.w, c.radius, &guide_span);
    ops::record_guided_coefficients(ctx, mp.span(), mip.span(), st.span(), a.span(), b.span(), c.planes, c.h, c.w, eps);
    ops::record_box_filter(ctx, a.span(), mp.span(), scratch.span(), c.planes, c.h, c.w, c.radius);
    ops::record_box_filter(ctx, b.span(), mip.span(), scratch.span(), c.planes, c.h, c.w, c.radius);
    ops::record_guided_output(ctx, mp.span(), mip.span(), st.span(), q.span(), c.planes, c.h, c.w);
  });
  EXPECT_TRUE(matches_reference(download(q), expected, "guided filter r" + std::to_string(c.radius)));
}

INSTANTIATE_TEST_SUITE_P(Shapes, GuidedFilterTest,
                         ::testing::Values(FilterCase{2, 29, 37, 3}, FilterCase{4, 48, 64, 9},
                                           FilterCase{1, 20, 90, 15}));

// The whole classic forward against its CPU reference: a textured slanted plane
// seen by the reference and two sources, each through its own camera.
TEST_F(GpuTest, ClassicStereoMatchesCpuReference) {
  const int w = 160, h = 128, views = 3;
  std::vector<std::vector<uint8_t>> pixels(views, std::vector<uint8_t>(static_cast<size_t>(w) * h * 3));
  net::DpsnetInput input;
  input.labels = 16;
  for (int v = 0; v < views; ++v) {
    const double f = 0.9 * w * (1 + 0.1 * v), cx = w / 2.0 + 2 * v, cy = h / 2.0 - v;
    const double tx = -0.08 * v;
    // The texture is painted on the world plane z = 2 + 0.2 x, so each view sees it from its own pose.
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const double rx = (x - cx) / f, ry = (y - cy) / f;
        const double z = (2.0 + 0.2 * tx) / (1.0 - 0.2 * rx);  // camera at (-tx, 0, 0) looking down +z
        const double wx = rx * z - tx, wy = ry * z;
        for (int c = 0; c < 3; ++c)
          pixels[v][(static_cast<size_t>(y) * w + x) * 3 + c] = static_cast<uint8_t>(
              127.5 + 60 * std::sin(9.0 * wx + c) * std::cos(7.0 * wy) + 40 * std::sin(23.0 * wx - 17.0 * wy));
      }
    net::ViewInput view;
    view.width = w;
    view.height = h;
    view.rgb = pixels[v].data();
    view.K = {f, 0, cx, 0, f, cy, 0, 0, 1};
    view.pose = {1, 0, 0, tx, 0, 1, 0, 0, 0, 0, 1, 0};
    if (v == 0)
      input.reference = view;
    else
      input.sources.push_back(view);
  }
  net::ClassicStereo classic(gpu());
  const auto got = classic.run(input).depth;
  const auto want = reference::classic_forward(input);
  const auto e = reference::relative_depth_error(got, want);
  std::printf("[error] classic vulkan vs cpu: depth median %.3g max %.3g\n", e.median, e.max);
  EXPECT_LE(e.median, 1e-4);
  EXPECT_LE(e.max, 1e-2);
  auto [lo, hi] = std::minmax_element(want.begin(), want.end());
  EXPECT_GT(*hi / *lo, 1.1) << "the slanted plane should give a varied depth map";
}

// A volume of more labels x pixels than one texel binding holds (the regression reads it
// through one) is refused before anything is allocated, naming the sizes.
TEST_F(GpuTest, ClassicStereoRefusesAVolumeBeyondOneTexelBinding) {
  const size_t texel_limit = ops::max_texel_binding_elements(gpu().device());
  // The widest map one storage binding of the classic path takes, and labels just past the limit.
  const int w = 4096, h = static_cast<int>(std::min<size_t>(8u << 20, ops::max_binding_elements(gpu().device())) / w);
  const int labels = static_cast<int>(texel_limit / (static_cast<size_t>(w) * h)) + 1;
  std::vector<uint8_t> pixels(static_cast<size_t>(w) * h * 3, 100);
  net::DpsnetInput input;
  input.labels = labels;
  net::ViewInput view;
  view.width = w;
  view.height = h;
  view.rgb = pixels.data();
  view.K = {0.9 * w, 0, w / 2.0, 0, 0.9 * w, h / 2.0, 0, 0, 1};
  view.pose = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  input.reference = view;
  view.pose[3] = -0.1;
  input.sources.push_back(view);
  net::ClassicOptions options;
  options.downscale = 1;
  net::ClassicStereo classic(gpu(), options);
  try {
    classic.run(input);
    ADD_FAILURE() << labels << " labels of " << w << "x" << h << " ran";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::LimitExceeded);
    EXPECT_NE(std::string(e.what()).find(std::to_string(labels) + " labels of 4096x"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace vkdps::testing
