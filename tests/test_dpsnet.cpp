// The whole DPSNet forward: Vulkan against the CPU reference network (random
// weights), and input validation.
#include <cmath>

#include "gpu_test.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "net/random_weights.hpp"
#include "reference/comparison.hpp"
#include "reference/dpsnet_reference.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

using reference::relative_depth_error;
using reference::relative_max_abs_error;

struct Scene {
  std::vector<std::vector<uint8_t>> pixels;
  net::DpsnetInput input;
};

// Smooth random textures; source views see the reference scene from poses a
// few degrees and centimetres away, through cameras of their own.
Scene make_scene(int h, int w, int sources, int labels, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  Scene s;
  for (int v = 0; v <= sources; ++v) {
    std::vector<uint8_t> px(static_cast<size_t>(h) * w * 3);
    double f[3] = {0.03 + 0.1 * u(rng), 0.03 + 0.1 * u(rng), 0.03 + 0.1 * u(rng)};
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c)
          px[(static_cast<size_t>(y) * w + x) * 3 + c] = static_cast<uint8_t>(
              127.5 + 100 * std::sin(f[c] * x + c) * std::cos(f[(c + 1) % 3] * y) + 20 * (u(rng) - 0.5));
    s.pixels.push_back(std::move(px));
  }
  for (int v = 0; v <= sources; ++v) {
    net::ViewInput view;
    view.width = w;
    view.height = h;
    view.rgb = s.pixels[v].data();
    // Every view its own camera (focal length and principal point), so that a
    // forward using the reference's intrinsics for a source (or the reverse) fails.
    const double f = 0.9 * w * (1 + 0.12 * v);
    view.K = {f, 0, w / 2.0 - 0.5 + 3 * v, 0, f * (1 - 0.02 * v), h / 2.0 + 0.5 - 2 * v, 0, 0, 1};
    double a = 0.03 * v, b = -0.02 * v;
    // Rotation about y then x, translation along x and z.
    double ca = std::cos(a), sa = std::sin(a), cb = std::cos(b), sb = std::sin(b);
    view.pose = {ca, sa * sb, sa * cb, 0.1 * v, 0, cb, -sb, -0.05 * v, -sa, ca * sb, ca * cb, 0.03 * v};
    if (v == 0)
      s.input.reference = view;
    else
      s.input.sources.push_back(view);
  }
  s.input.labels = labels;
  s.input.min_depth = 0.5f;
  return s;
}

// With the kernels the device gets, and with the GPUs' kernels (pixel lanes, Winograd F(2x2))
// whatever the device, so that lavapipe checks both.
class VulkanForwardTest : public GpuTest, public ::testing::WithParamInterface<bool> {};

TEST_P(VulkanForwardTest, MatchesCpuReference) {
  WeightsFile weights = net::random_dpsnet_weights(42);
  const net::ConvKernelChoice choice = GetParam() ? net::ConvKernelChoice(ops::ConvDevice{ops::ConvDeviceClass::Gpu})
                                                  : net::ConvKernelChoice(gpu().device());
  net::DeviceWeights device_weights(gpu(), weights, choice);
  net::DpsnetVulkan vulkan(gpu(), device_weights);
  Scene scene = make_scene(130, 150, 2, 10, 3);
  net::DpsnetOptions options;
  options.initial_depth = true;
  options.volumes = true;
  auto got = vulkan.run(scene.input, options);
  auto want = reference::dpsnet_forward(weights, scene.input);

  double cost_err = relative_max_abs_error(got.cost, want.cost);
  double refined_err = relative_max_abs_error(got.refined, want.refined);
  auto depth = relative_depth_error(got.depth, want.depth);
  auto initial = relative_depth_error(got.initial_depth, want.initial_depth);
  std::printf(
      "[error] vulkan vs cpu: cost %.3g, refined %.3g, depth median %.3g max %.3g, initial depth median %.3g max "
      "%.3g\n",
      cost_err, refined_err, depth.median, depth.max, initial.median, initial.max);
  EXPECT_LE(cost_err, 1e-4);
  EXPECT_LE(refined_err, 1e-4);
  EXPECT_LE(depth.median, 1e-4);
  EXPECT_LE(depth.max, 1e-2);
  EXPECT_LE(initial.median, 1e-4);
  EXPECT_LE(initial.max, 1e-2);
  // The check is only meaningful if the random network produces a varied depth map.
  auto [lo, hi] = std::minmax_element(want.depth.begin(), want.depth.end());
  EXPECT_GT(*hi / *lo, 1.2) << "random weights gave a nearly constant depth map";
}

INSTANTIATE_TEST_SUITE_P(Kernels, VulkanForwardTest, ::testing::Values(false, true),
                         [](const auto& info) { return info.param ? "gpu_kernels" : "device_kernels"; });

// The parity measures cannot be fooled by NaN, infinity, a size mismatch or a
// non-positive expected depth: each gives +infinity, which fails every bound.
TEST(ParityMeasureTest, NonFiniteValuesAndSizeMismatchFail) {
  const float nan = std::nanf(""), inf = INFINITY;
  const std::vector<float> good = {1.0f, 2.0f, 3.0f, 4.0f};
  EXPECT_EQ(relative_max_abs_error(good, good), 0.0);
  EXPECT_NEAR(relative_max_abs_error({1.0f, 2.0f, 3.0f, 4.4f}, good), 0.1, 1e-6);
  auto all_nan = std::vector<float>(4, nan);
  auto one_inf = good;
  one_inf[2] = inf;
  for (const auto& bad : {all_nan, one_inf, std::vector<float>{1.0f, 2.0f, 3.0f}, std::vector<float>{}}) {
    EXPECT_EQ(relative_max_abs_error(bad, good), INFINITY);
    EXPECT_EQ(relative_max_abs_error(good, bad), INFINITY);
    EXPECT_EQ(relative_depth_error(bad, good).median, INFINITY);
    EXPECT_EQ(relative_depth_error(bad, good).max, INFINITY);
    EXPECT_EQ(relative_depth_error(good, bad).median, INFINITY);
  }
  auto half_nan = good;
  half_nan[0] = half_nan[1] = nan;
  EXPECT_EQ(relative_depth_error(half_nan, good).median, INFINITY);
  EXPECT_EQ(relative_depth_error(good, {1.0f, 0.0f, 3.0f, 4.0f}).median, INFINITY) << "an expected depth of 0";
  auto e = relative_depth_error({1.0f, 2.0f, 3.3f, 4.0f}, good);
  EXPECT_EQ(e.median, 0.0);
  EXPECT_NEAR(e.max, 0.1, 1e-6);
}

// Bad input is rejected before any device work, with a message naming the fault.
void expect_rejected(const net::DpsnetInput& input, const std::string& fragment) {
  try {
    net::validate_input(input);
    ADD_FAILURE() << "accepted input that should fail with '" << fragment << "'";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::InvalidArgument);
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(DpsnetInputTest, RejectsBadInput) {
  Scene scene = make_scene(128, 160, 2, 8, 1);
  EXPECT_NO_THROW(net::validate_input(scene.input));
  auto bad = [&] { return scene.input; };

  auto small = bad();
  small.reference.height = 120;
  expect_rejected(small, "at least 128x128");
  auto sizes = bad();
  sizes.sources[1].width = 150;
  expect_rejected(sizes, "all views must have one size");
  auto none = bad();
  none.sources.clear();
  expect_rejected(none, "at least one source view");
  auto nan_k = bad();
  nan_k.sources[0].K[2] = std::nan("");
  expect_rejected(nan_k, "source view 1: intrinsic matrix entry 2 is not finite");
  auto singular = bad();
  singular.reference.K[4] = 0;
  expect_rejected(singular, "focal lengths must be positive");
  auto inf_pose = bad();
  inf_pose.sources[1].pose[7] = INFINITY;
  expect_rejected(inf_pose, "source view 2: pose entry 7 is not finite");
  auto not_rotation = bad();
  not_rotation.reference.pose[0] = 2.0;
  expect_rejected(not_rotation, "not a rotation");
  auto labels = bad();
  labels.labels = 1;
  expect_rejected(labels, "label count");
  auto depth = bad();
  depth.min_depth = -1;
  expect_rejected(depth, "min depth");
  // Geometry that is no camera, or a source that shows no parallax.
  auto huge_focal = bad();
  huge_focal.sources[0].K[0] = 1e300;
  expect_rejected(huge_focal, "source view 1: focal length");
  auto tiny_focal = bad();
  tiny_focal.reference.K[4] = 1e-300;
  expect_rejected(tiny_focal, "the reference view: focal length");
  auto far_centre = bad();
  far_centre.sources[0].K[2] = 1e6;
  expect_rejected(far_centre, "principal point");
  auto far_away = bad();
  far_away.sources[1].pose[3] = 1e30;
  expect_rejected(far_away, "source view 2: pose translation");
  auto same_centre = bad();
  same_centre.sources[0].pose = same_centre.reference.pose;
  expect_rejected(same_centre, "source view 1: its centre is 0.000000 m from the reference's");
  auto near_centre = bad();
  near_centre.sources[1].pose = near_centre.reference.pose;
  near_centre.sources[1].pose[3] += 1e-5;  // 10 um: a fraction of a pixel over the whole sweep
  expect_rejected(near_centre, "no depth can be told apart");
}

}  // namespace
}  // namespace vkdps::testing
