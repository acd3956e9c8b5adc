// Parity of depth_regression.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails.
#include <cmath>

#include "gpu_test.hpp"
#include "ops/depth_regression.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::testing {
namespace {

struct RegressionCase {
  int labels, h, w, oh, ow;
  float min_depth, cost_offset, cost_scale;
  bool peak = false;
};

class DepthRegressionTest : public GpuTest, public ::testing::WithParamInterface<RegressionCase> {};

TEST_P(DepthRegressionTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(8);
  auto cost = random_values(static_cast<size_t>(c.labels) * c.h * c.w, rng, c.cost_offset - c.cost_scale,
                            c.cost_offset + c.cost_scale);
  std::vector<float> expected_confidence;
  auto expected = reference::depth_regression(cost.data(), c.labels, c.h, c.w, c.oh, c.ow, c.min_depth, 1.0f,
                                              &expected_confidence, c.peak);
  DeviceArray in = upload(cost), out = poisoned(expected.size()), confidence = poisoned(expected.size());
  ops::DepthRegressionArgs args{in.span(), out.span(), c.labels, c.h, c.w, c.oh, c.ow, c.min_depth};
  args.confidence = confidence.span();
  args.peak = c.peak;
  run_ops([&](ops::OpContext& ctx) { ops::record_depth_regression(ctx, args); });
  // Built from a std::string on the left: GCC 12 reports `"literal" + std::string` as an
  // overlapping memcpy (-Wrestrict, GCC bug 105329).
  const std::string shape = std::to_string(c.labels) + " labels " + std::to_string(c.h) + "x" + std::to_string(c.w) +
                            " -> " + std::to_string(c.oh) + "x" + std::to_string(c.ow);
  EXPECT_TRUE(matches_reference(download(out), expected, "depth regression " + shape));
  EXPECT_TRUE(matches_reference(download(confidence), expected_confidence, "confidence " + shape));
  for (float v : expected_confidence) ASSERT_TRUE(v > 0 && v <= 1.0f + 1e-6f) << v;
}

// A cost quadratic in the label: the parabola through the best label and its
// neighbours finds the true, sub-label, minimum; the soft-argmin of so sharp a
// softmax stays near the best label.
TEST_F(GpuTest, DepthRegressionPeakRefinesBetweenLabels) {
  const int labels = 32, h = 2, w = 3;
  const size_t plane = h * w;
  const double truth = 10.3;
  std::vector<float> cost(labels * plane);
  for (int l = 0; l < labels; ++l)
    for (size_t i = 0; i < plane; ++i) cost[l * plane + i] = static_cast<float>(-20 * (l - truth) * (l - truth));
  DeviceArray in = upload(cost), peak = poisoned(plane), soft = poisoned(plane);
  ops::DepthRegressionArgs args{in.span(), peak.span(), labels, h, w, h, w, 0.5f};
  args.peak = true;
  ops::DepthRegressionArgs soft_args{in.span(), soft.span(), labels, h, w, h, w, 0.5f};
  run_ops([&](ops::OpContext& ctx) {
    ops::record_depth_regression(ctx, args);
    ops::record_depth_regression(ctx, soft_args);
  });
  const float expected = static_cast<float>(labels * 0.5 / truth);
  for (float d : download(peak)) EXPECT_NEAR(d, expected, 1e-4f);
  for (float d : download(soft)) EXPECT_GT(std::abs(d - expected), 1e-2f);
}

// A distribution peaked on one label puts nearly all its mass in the four
// labels around it; a flat one puts 4/L there.
TEST_F(GpuTest, DepthRegressionConfidenceOfPeakedAndFlatCosts) {
  const int labels = 32, h = 4, w = 4;
  const size_t plane = h * w;
  std::vector<float> cost(labels * plane, 0.0f);
  for (size_t i = 0; i < plane / 2; ++i) cost[10 * plane + i] = 40.0f;  // peaked at label 10
  DeviceArray in = upload(cost), out = poisoned(plane), confidence = poisoned(plane);
  ops::DepthRegressionArgs args{in.span(), out.span(), labels, h, w, h, w, 0.5f};
  args.confidence = confidence.span();
  run_ops([&](ops::OpContext& ctx) { ops::record_depth_regression(ctx, args); });
  const auto got = download(confidence);
  for (size_t i = 0; i < plane; ++i) {
    if (i < plane / 2)
      EXPECT_GT(got[i], 0.999f) << i;
    else
      EXPECT_NEAR(got[i], 4.0f / labels, 1e-5f) << i;
  }
}

// With far_limit, depth and confidence are 0 where the depth is not in (0, far_limit]
// (vkdps::mask_invalid_depth's rule) and bit for bit the raw op's elsewhere. A cost peaked
// at label 0 regresses to labels * min_depth / 1e-16, far beyond the limit; a NaN cost gives a
// NaN depth under the soft-argmin.
TEST_F(GpuTest, DepthRegressionFarLimitMasksAsTheHostRule) {
  const int labels = 16, h = 9, w = 13, oh = 36, ow = 52;
  const float min_depth = 0.5f, far_limit = labels * min_depth;
  const size_t plane = static_cast<size_t>(h) * w, out_plane = static_cast<size_t>(oh) * ow;
  std::mt19937 rng(8);
  auto cost = random_values(labels * plane, rng, -3.0f, 3.0f);
  for (size_t i = 0; i < plane / 3; ++i) cost[i] = 40.0f;  // label 0 of the first rows
  for (bool peak : {false, true}) {
    std::vector<float> volume = cost;
    if (!peak) volume[plane - 1] = std::nanf("");  // the last pixel's label 0
    std::vector<float> expected_confidence;
    const auto expected = reference::depth_regression(volume.data(), labels, h, w, oh, ow, min_depth, 1.0f,
                                                      &expected_confidence, peak, far_limit);
    DeviceArray in = upload(volume), masked = poisoned(out_plane), masked_confidence = poisoned(out_plane);
    DeviceArray raw = poisoned(out_plane), raw_confidence = poisoned(out_plane);
    ops::DepthRegressionArgs args{in.span(), masked.span(), labels, h, w, oh, ow, min_depth};
    args.confidence = masked_confidence.span();
    args.peak = peak;
    args.far_limit = far_limit;
    ops::DepthRegressionArgs raw_args = args;
    raw_args.depth = raw.span();
    raw_args.confidence = raw_confidence.span();
    raw_args.far_limit = 0;
    run_ops([&](ops::OpContext& ctx) {
      ops::record_depth_regression(ctx, args);
      ops::record_depth_regression(ctx, raw_args);
    });
    const std::string what = peak ? "peak" : "soft-argmin";
    EXPECT_TRUE(matches_reference(download(masked), expected, "masked depth, " + what));
    EXPECT_TRUE(matches_reference(download(masked_confidence), expected_confidence, "masked confidence, " + what));
    const auto depth = download(masked), confidence = download(masked_confidence);
    const auto raw_depth = download(raw), raw_conf = download(raw_confidence);
    size_t zeros = 0;
    for (size_t i = 0; i < out_plane; ++i) {
      const bool invalid = !(raw_depth[i] > 0 && raw_depth[i] <= far_limit);
      zeros += invalid;
      EXPECT_EQ(depth[i], invalid ? 0.0f : raw_depth[i]) << what << " " << i;
      EXPECT_EQ(confidence[i], invalid ? 0.0f : raw_conf[i]) << what << " " << i;
    }
    // Both kinds of pixel are there, so neither comparison passes vacuously.
    EXPECT_GT(zeros, 0u) << what;
    EXPECT_LT(zeros, out_plane) << what;
    if (!peak) {
      EXPECT_TRUE(std::isnan(raw_depth[out_plane - 1]));
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, DepthRegressionTest,
                         ::testing::Values(RegressionCase{16, 9, 13, 36, 52, 0.5f, 0.0f, 3.0f},
                                           RegressionCase{7, 10, 10, 10, 10, 0.25f, 0.0f, 1.0f},
                                           RegressionCase{64, 30, 40, 120, 160, 0.5f, 0.0f, 5.0f},
                                           // Costs near 1000: exp overflows unless the max is subtracted.
                                           RegressionCase{24, 11, 5, 43, 21, 0.5f, 1000.0f, 4.0f},
                                           // The classic method's parabola-refined peak.
                                           RegressionCase{16, 9, 13, 36, 52, 0.5f, 0.0f, 3.0f, true},
                                           RegressionCase{64, 30, 40, 60, 80, 0.5f, 0.0f, 20.0f, true}));

}  // namespace
}  // namespace vkdps::testing
