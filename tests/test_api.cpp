// The public API (vkdps/vkdps.hpp): two threads sharing one context and one
// weights object, the asynchronous path, and misuse errors.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <algorithm>
#include <thread>
#include <unistd.h>

#include "net/random_weights.hpp"
#include "ops/patchmatch.hpp"
#include "recon/reconstruct.hpp"
#include "vk/fault_injection.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps::testing {
namespace {

struct Views {
  int w = 128, h = 128;
  std::vector<uint8_t> ref, src;
  DepthRequest request;
};

Views make_views(double shift, int w = 128, int h = 128) {
  Views v;
  v.w = w;
  v.h = h;
  v.ref.resize(v.w * v.h * 3);
  v.src.resize(v.w * v.h * 3);
  for (int y = 0; y < v.h; ++y)
    for (int x = 0; x < v.w; ++x)
      for (int c = 0; c < 3; ++c) {
        auto tex = [&](double u) {
          return 128 + 60 * std::sin(0.31 * u + c) * std::cos(0.17 * y) + 30 * std::sin(0.09 * u + 0.05 * y);
        };
        v.ref[(y * v.w + x) * 3 + c] = static_cast<uint8_t>(tex(x));
        v.src[(y * v.w + x) * 3 + c] = static_cast<uint8_t>(tex(x + shift));
      }
  const double f = 100;
  v.request.reference = {{v.w, v.h, v.ref.data()},
                         {{f, 0, 64, 0, f, 64, 0, 0, 1}, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}}};
  v.request.sources.push_back(
      {{v.w, v.h, v.src.data()}, {v.request.reference.camera.K, {1, 0, 0, -0.1, 0, 1, 0, 0, 0, 0, 1, 0}}});
  v.request.labels = 6;
  return v;
}

class ApiTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    path_ = (std::filesystem::temp_directory_path() / ("vkdps_api_" + std::to_string(::getpid()) + ".vkdpsw")).string();
    WeightsFile::save(path_, WeightsHeader{}, net::random_dpsnet_weights(9).tensors(), false);
  }
  static void TearDownTestSuite() { std::filesystem::remove(path_); }
  static std::string path_;
};
std::string ApiTest::path_;

// The suite's environment (VKDPS_VALIDATION=1) reaches contexts made with default options,
// so every test here runs under the Khronos validation layer and a message would fail it.
TEST_F(ApiTest, DefaultContextRunsUnderTheValidationLayer) {
  Context context;
  EXPECT_TRUE(context.validation_enabled());
}

TEST_F(ApiTest, TwoThreadsShareContextAndWeights) {
  auto context = std::make_shared<Context>();
  auto weights = Weights::load(path_);
  Views a = make_views(4.0), b = make_views(9.0);
  // Sequential results first, on one estimator.
  DepthEstimator single(context, weights);
  const auto want_a = single.run(a.request).depth.values;
  const auto want_b = single.run(b.request).depth.values;
  ASSERT_NE(want_a, want_b);

  std::vector<float> got_a[2], got_b[2];
  std::thread t1([&] {
    DepthEstimator e(context, weights);
    for (auto& out : got_a) out = e.run(a.request).depth.values;
  });
  std::thread t2([&] {
    DepthEstimator e(context, weights);
    for (auto& out : got_b) out = e.run(b.request).depth.values;
  });
  t1.join();
  t2.join();
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(got_a[i], want_a) << "thread 1, run " << i;
    EXPECT_EQ(got_b[i], want_b) << "thread 2, run " << i;
  }
  EXPECT_EQ(context->validation_message_count(), 0u);
}

// A DPSNet estimator creates its pipelines when it is constructed: its first forward, of any
// size, label count or view count, with or without the initial depth, creates none. The
// classic method creates its pipelines in its first forward, or in warm_up(), after which
// the first forward creates none; the result is the same either way.
TEST_F(ApiTest, PipelinesExistBeforeTheFirstForward) {
  Views v = make_views(5.0);
  DepthResult want;
  {
    DepthEstimator fresh(std::make_shared<Context>(), Weights::load(path_));
    want = fresh.run(v.request);
    EXPECT_EQ(want.pipeline_seconds, 0.0) << "DPSNet's first forward";
  }
  for (bool dpsnet : {true, false}) {
    auto context = std::make_shared<Context>();
    if (!dpsnet) {
      DepthEstimator cold = DepthEstimator::classic(context);
      EXPECT_GT(cold.run(v.request).pipeline_seconds, 0.0) << "the classic method's first forward";
      context = std::make_shared<Context>();
    }
    DepthEstimator warm = dpsnet ? DepthEstimator(context, Weights::load(path_)) : DepthEstimator::classic(context);
    warm.warm_up(v.w, v.h, v.request.labels, 1);
    const DepthResult got = warm.run(v.request);
    EXPECT_EQ(got.pipeline_seconds, 0.0) << warm.method();
    if (dpsnet) {
      EXPECT_EQ(got.depth.values, want.depth.values);
      Views larger = make_views(5.0, 160, 144);
      DepthRequest& other = larger.request;
      other.labels = 24;
      other.initial_depth = true;
      other.sources.push_back(other.sources[0]);
      other.sources[1].camera.world_to_camera[3] *= 2;
      EXPECT_EQ(DepthEstimator(std::make_shared<Context>(), Weights::load(path_)).run(other).pipeline_seconds, 0.0)
          << "a first forward of another size, label and view count, with the initial depth";
    }
    // On lavapipe no pipeline depends on the size (vk/buffer.hpp says what its variants do).
    if (context->device().type == "cpu") {
      EXPECT_EQ(warm.run(make_views(5.0, 160, 144).request).pipeline_seconds, 0.0) << warm.method();
    }
    try {
      warm.warm_up(0, v.h, v.request.labels, 1);
      ADD_FAILURE() << "warm_up of a 0-wide view was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidArgument);
      EXPECT_NE(std::string(e.what()).find("warm_up"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("0x128"), std::string::npos) << e.what();
    }
    EXPECT_EQ(context->validation_message_count(), 0u);
  }
}

TEST_F(ApiTest, SubmitThenWaitEqualsRun) {
  auto context = std::make_shared<Context>();
  DepthEstimator e(context, Weights::load(path_));
  Views v = make_views(5.0);
  const auto want = e.run(v.request).depth.values;
  Submission s = e.submit(v.request);
  EXPECT_THROW(e.submit(v.request), Error) << "a second forward while one is in flight must be refused";
  auto result = s.wait();
  EXPECT_TRUE(s.ready());
  EXPECT_EQ(result.depth.values, want);
  EXPECT_THROW(s.wait(), Error) << "a submission is waited for once";
}

// A Submission follows its estimator when that is moved, and reports the
// estimator's destruction (which waits for the device) as an Error.
TEST_F(ApiTest, SubmissionFollowsAMovedEstimator) {
  auto context = std::make_shared<Context>();
  DepthEstimator first(context, Weights::load(path_));
  Views v = make_views(5.0);
  const auto want = first.run(v.request).depth.values;
  Submission s = first.submit(v.request);
  DepthEstimator moved = std::move(first);
  EXPECT_EQ(s.wait().depth.values, want);
  EXPECT_TRUE(s.ready());
  Submission orphan = moved.submit(v.request);
  { DepthEstimator destroyed = std::move(moved); }
  EXPECT_THROW(orphan.ready(), Error);
  EXPECT_THROW(orphan.wait(), Error);
}

// Float host pixels holding the same values as the 8-bit ones give DPSNet's depth bit for bit;
// the classic method converts 8-bit images to integer grey levels, float ones exactly, so it
// agrees closely rather than exactly.
TEST_F(ApiTest, FloatHostPixelsEqualEightBitPixels) {
  auto context = std::make_shared<Context>();
  DepthEstimator dpsnet(context, Weights::load(path_));
  auto classic = DepthEstimator::classic(context);
  Views v = make_views(5.0);
  std::vector<float> ref_f(v.ref.begin(), v.ref.end()), src_f(v.src.begin(), v.src.end());
  DepthRequest as_float = v.request;
  as_float.reference.image.pixels = nullptr;
  as_float.reference.image.pixels_f32 = ref_f.data();
  as_float.sources[0].image.pixels = nullptr;
  as_float.sources[0].image.pixels_f32 = src_f.data();
  EXPECT_EQ(dpsnet.run(as_float).depth.values, dpsnet.run(v.request).depth.values);
  auto a = classic.run(as_float).depth.values, b = classic.run(v.request).depth.values;
  std::vector<double> rel(a.size());
  for (size_t i = 0; i < a.size(); ++i) rel[i] = std::fabs(a[i] - b[i]) / b[i];
  std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
  EXPECT_LT(rel[rel.size() / 2], 1e-2);
}

TEST_F(ApiTest, MisuseIsReportedNotCrashed) {
  auto context = std::make_shared<Context>();
  auto classic = DepthEstimator::classic(context);
  Views v = make_views(5.0);
  DepthRequest device_request = v.request;
  device_request.reference.image.pixels = nullptr;
  device_request.reference.image.vk_buffer = reinterpret_cast<VkBuffer>(uintptr_t{1});
  EXPECT_THROW(classic.run(device_request), Error);
  EXPECT_THROW(classic.submit(v.request), Error);
  EXPECT_THROW(classic.collect(), Error);
  DepthEstimator dpsnet(context, Weights::load(path_));
  EXPECT_THROW(dpsnet.collect(), Error) << "collect() before record()";
  try {
    Weights::load("/nonexistent/weights.vkdpsw");
    FAIL() << "loading a missing file must throw";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::InvalidInput);
    EXPECT_NE(std::string(e.what()).find("/nonexistent/weights.vkdpsw"), std::string::npos);
  }
  ExternalVulkan bad{};
  EXPECT_THROW(Context{bad}, Error);
}

// PatchMatch through the API: normals come back; views' depth maps are its inputs only, and
// either every source has one or none does.
// PatchMatch keeps sources' texels by Image::feature_id: a second request that names the same
// images reuses them at both levels (coarse and full), with the result of a request without ids.
TEST_F(ApiTest, PatchMatchReusesSourceImagesById) {
  auto context = std::make_shared<Context>();
  auto patchmatch = DepthEstimator::patchmatch(context);
  Views v = make_views(5.0);
  DepthRequest two_sources = v.request;
  two_sources.sources.push_back(v.request.sources[0]);
  const DepthResult without = patchmatch.run(two_sources);
  EXPECT_EQ(without.features_reused, 0);
  two_sources.sources[0].image.feature_id = 7;
  two_sources.sources[1].image.feature_id = 7;  // the same image twice: prepared once per level
  const DepthResult first = patchmatch.run(two_sources);
  EXPECT_EQ(first.features_reused, 2);
  const DepthResult second = patchmatch.run(two_sources);
  EXPECT_EQ(second.features_reused, 4);
  EXPECT_EQ(second.depth.values, without.depth.values);
  EXPECT_EQ(second.normals.values, without.normals.values);
  EXPECT_EQ(second.confidence.values, without.confidence.values);
  // The cache keeps the 32 most recently used texels (16 images at two levels): after 16 other
  // ids, id 7 is gone.
  DepthRequest other = two_sources;
  for (uint64_t id = 100; id < 116; id += 2) {
    other.sources[0].image.feature_id = id;
    other.sources[1].image.feature_id = id + 1;
    EXPECT_EQ(patchmatch.run(other).features_reused, 0);
  }
  EXPECT_EQ(patchmatch.run(two_sources).features_reused, 2);
}

TEST_F(ApiTest, CreateMakesEachMethodFromItsEnum) {
  auto context = std::make_shared<Context>();
  auto weights = Weights::load(path_);
  for (const Method method : {Method::Dpsnet, Method::Classic, Method::PatchMatch}) {
    const bool dpsnet = method == Method::Dpsnet;
    DepthEstimator estimator = DepthEstimator::create(context, method, dpsnet ? weights : nullptr);
    EXPECT_EQ(estimator.kind(), method);
    EXPECT_STREQ(estimator.method(), method_name(method));
    EXPECT_EQ(parse_method(method_name(method)), method);
    // DPSNet needs weights; the weights-free methods refuse them.
    EXPECT_THROW(DepthEstimator::create(context, method, dpsnet ? nullptr : weights), Error);
  }
  EXPECT_THROW(parse_method("PatchMatch"), Error);
}

// Runs `f`, expects a vkdps::Error with `code` whose message contains `part`.
template <typename F>
void expect_error(F&& f, ErrorCode code, const std::string& part = "") {
  try {
    f();
    ADD_FAILURE() << "no vkdps::Error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
  }
}

// check_fits refuses what run() refuses for its size, labels or sources, and passes what
// run() takes, for every method; warm_up refuses an absurd source count before it builds
// the views.
TEST_F(ApiTest, CheckFitsAgreesWithRunForEveryMethod) {
  auto context = std::make_shared<Context>();
  auto weights = Weights::load(path_);
  for (const Method method : {Method::Dpsnet, Method::Classic, Method::PatchMatch}) {
    DepthEstimator estimator = DepthEstimator::create(context, method, method == Method::Dpsnet ? weights : nullptr);
    SCOPED_TRACE(estimator.method());
    Views small = make_views(5.0, 96, 128);
    // The message names the method refusing, not always DPSNet.
    const char* name = method == Method::Dpsnet    ? "DPSNet"
                       : method == Method::Classic ? "the classic method"
                                                   : "PatchMatch";
    expect_error([&] { estimator.run(small.request); }, ErrorCode::InvalidArgument,
                 std::string(name) + " needs at least 128x128");
    expect_error([&] { estimator.check_fits(96, 128, small.request.labels, 1); }, ErrorCode::InvalidArgument,
                 "needs at least 128x128");
    Views fits = make_views(5.0, 160, 128);
    fits.request.labels = 8;
    EXPECT_NO_THROW(estimator.check_fits(160, 128, 8, 1));
    EXPECT_NO_THROW(estimator.run(fits.request));
    expect_error([&] { estimator.warm_up(160, 128, 8, 1000000); }, ErrorCode::LimitExceeded);
  }
  // The classic method's filtered volume is one texel binding: labels beyond it are
  // refused by both.
  DepthEstimator classic = DepthEstimator::classic(context);
  expect_error([&] { classic.check_fits(1024, 1024, 1 << 20, 1); }, ErrorCode::LimitExceeded, "per texel binding");
  // PatchMatch takes at most 8 sources.
  DepthEstimator patchmatch = DepthEstimator::patchmatch(context);
  expect_error([&] { patchmatch.check_fits(160, 128, 8, 9); }, ErrorCode::LimitExceeded, "at most 8 source views");
}

// Every method's result is masked as the CLI and Python return it (0 where invalid,
// confidence 0 there too); raw_depth gives the depth as computed.
TEST_F(ApiTest, ResultsAreMaskedUnlessRawDepthIsAsked) {
  auto context = std::make_shared<Context>();
  auto weights = Weights::load(path_);
  size_t masked_pixels = 0;
  for (const Method method : {Method::Dpsnet, Method::Classic, Method::PatchMatch}) {
    DepthEstimator estimator = DepthEstimator::create(context, method, method == Method::Dpsnet ? weights : nullptr);
    SCOPED_TRACE(estimator.method());
    Views v = make_views(5.0, 160, 128);
    v.request.labels = 8;
    v.request.raw_depth = true;
    DepthResult expected = estimator.run(v.request);
    const float far_limit = v.request.labels * v.request.min_depth;
    for (float d : expected.depth.values) masked_pixels += !(d > 0 && d <= far_limit);
    mask_invalid_depth(expected.depth, &expected.confidence, far_limit,
                       expected.normals.values.empty() ? nullptr : &expected.normals);
    v.request.raw_depth = false;
    const DepthResult masked = estimator.run(v.request);
    EXPECT_EQ(masked.depth.values, expected.depth.values);
    EXPECT_EQ(masked.confidence.values, expected.confidence.values);
    EXPECT_EQ(masked.normals.values, expected.normals.values);
  }
  EXPECT_GT(masked_pixels, 0u) << "no pixel to mask: the test would pass without the mask";
}

TEST_F(ApiTest, PatchMatchTakesViewMapsAndReturnsNormals) {
  auto context = std::make_shared<Context>();
  auto patchmatch = DepthEstimator::patchmatch(context);
  EXPECT_STREQ(patchmatch.method(), "patchmatch");
  Views v = make_views(5.0);
  const DepthResult first = patchmatch.run(v.request);
  const size_t plane = first.depth.values.size();
  ASSERT_EQ(first.normals.values.size(), 3 * plane);
  EXPECT_EQ(first.normals.width, first.depth.width);
  // Started from its own result, with the source's depth (here the reference's, a wrong one for
  // the source, which the geometric term must survive): a valid map again.
  DepthRequest again = v.request;
  again.reference.depth = first.depth.values.data();
  again.reference.normals = first.normals.values.data();
  again.sources[0].depth = first.depth.values.data();
  const DepthResult second = patchmatch.run(again);
  EXPECT_EQ(second.depth.values.size(), plane);
  DepthRequest half = again;
  half.reference.normals = nullptr;  // depth without normals
  EXPECT_THROW(patchmatch.run(half), Error);
  auto classic = DepthEstimator::classic(context);
  EXPECT_THROW(classic.run(again), Error) << "the classic method must refuse views' maps";
  EXPECT_TRUE(classic.run(v.request).normals.values.empty());
  DepthRequest device_request = v.request;
  device_request.reference.image.pixels = nullptr;
  device_request.reference.image.vk_buffer = reinterpret_cast<VkBuffer>(uintptr_t{1});
  EXPECT_THROW(patchmatch.run(device_request), Error);
  EXPECT_THROW(patchmatch.submit(v.request), Error);
  EXPECT_NO_THROW(patchmatch.check_fits(640, 480, 64, 8));
  EXPECT_THROW(patchmatch.check_fits(640, 480, 64, 9), Error);
}

// The CLI and reconstruct refuse more sources than the shader holds, by one constant each.
TEST(PatchMatchLimits, TheSourceLimitIsTheShaders) {
  EXPECT_EQ(recon::kPatchMatchMaxSources, ops::patchmatch_max_sources());
}

// The device memory in use next to an estimator's forwards, as check_fits()
// reports it when refusing a request far beyond the heap ("... with N MiB in use").
int mib_in_use(const DepthEstimator& estimator) {
  try {
    estimator.check_fits(16384, 16384, 64, 1);
  } catch (const Error& e) {
    const std::string message = e.what();
    const auto end = message.find(" MiB in use");
    const auto start = message.rfind(' ', end - 1);
    if (end != std::string::npos && start != std::string::npos)
      return std::stoi(message.substr(start + 1, end - start));
  }
  ADD_FAILURE() << "check_fits did not report the memory in use";
  return -1;
}

// A submission whose wait fails (the device lost, injected at the fence wait)
// is discarded at once: Submission::wait() throws DeviceLost, the forward's
// device memory is released before the next forward, the features it was
// computing are not kept for reuse, and the next forward gives the depth it
// gave before.
TEST_F(ApiTest, AFailedSubmissionIsDiscarded) {
  auto context = std::make_shared<Context>();
  DepthEstimator dpsnet(context, Weights::load(path_));
  const int w = 512, h = 384;  // a workspace of tens of MiB, visible in whole MiB
  std::vector<uint8_t> ref(w * h * 3), src(w * h * 3);
  for (size_t i = 0; i < ref.size(); ++i) {
    ref[i] = static_cast<uint8_t>((i * 2654435761u) >> 24);
    src[i] = static_cast<uint8_t>((i * 2246822519u) >> 24);
  }
  DepthRequest request;
  request.reference = {{w, h, ref.data()}, {{300, 0, 256, 0, 300, 192, 0, 0, 1}, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}}};
  request.sources.push_back(
      {{w, h, src.data()}, {request.reference.camera.K, {1, 0, 0, -0.1, 0, 1, 0, 0, 0, 0, 1, 0}}});
  request.labels = 4;
  const DepthResult want = dpsnet.run(request);
  const int idle = mib_in_use(dpsnet);
  request.reference.image.feature_id = 1;
  request.sources[0].image.feature_id = 2;
  vk::arm_fault(vk::Fault::DeviceLost, 1);
  Submission failing = dpsnet.submit(request);
  EXPECT_GT(mib_in_use(dpsnet), idle + 8) << "the forward in flight holds its workspace";
  try {
    failing.wait();
    ADD_FAILURE() << "the injected device loss did not reach wait()";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::DeviceLost) << e.what();
  }
  vk::disarm_faults();
  EXPECT_EQ(mib_in_use(dpsnet), idle) << "the failed forward still holds device memory";
  EXPECT_THROW(failing.wait(), Error) << "a failed submission cannot be waited for again";
  const DepthResult rerun = dpsnet.submit(request).wait();
  EXPECT_EQ(rerun.features_reused, 0) << "features of the failed forward were kept";
  EXPECT_EQ(rerun.depth.values, want.depth.values);
  EXPECT_EQ(dpsnet.submit(request).wait().features_reused, 2);
}

}  // namespace
}  // namespace vkdps::testing
