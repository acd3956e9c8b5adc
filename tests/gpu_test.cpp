#include "gpu_test.hpp"

#include <cmath>
#include <cstdio>
#include <limits>

namespace vkdps::testing {

GpuContext& gpu() {
  static std::unique_ptr<GpuContext> context = [] {
    GpuContextOptions options;
    options.validation = true;
    const char* sync = std::getenv("VKDPS_SYNC_VALIDATION");
    options.sync_validation = sync != nullptr && std::string(sync) == "1";
    auto ctx = std::make_unique<GpuContext>(options);
    std::printf("[device] %s (%s)\n", ctx->device().info().name.c_str(), ctx->device().info().driver.c_str());
    return ctx;
  }();
  return *context;
}

DeviceArray upload(const std::vector<float>& values) {
  DeviceArray array{gpu().create_buffer(values.size() * 4), values.size()};
  gpu().upload(array.buffer, values.data(), values.size() * 4);
  return array;
}

DeviceArray poisoned(size_t count) {
  return upload(std::vector<float>(count, std::numeric_limits<float>::quiet_NaN()));
}

std::vector<float> download(const DeviceArray& array) {
  std::vector<float> values(array.count);
  gpu().download(array.buffer, values.data(), values.size() * 4);
  return values;
}

std::vector<float> random_values(size_t count, std::mt19937& rng, float lo, float hi) {
  std::uniform_real_distribution<float> dist(lo, hi);
  std::vector<float> values(count);
  for (auto& v : values) v = dist(rng);
  return values;
}

::testing::AssertionResult matches_reference(const std::vector<float>& actual, const std::vector<float>& expected,
                                             const std::string& what, double tolerance) {
  if (actual.size() != expected.size())
    return ::testing::AssertionFailure() << what << ": size " << actual.size() << " vs " << expected.size();
  double max_ref = 0, max_err = 0;
  size_t worst = 0;
  for (size_t i = 0; i < actual.size(); ++i) {
    if (!std::isfinite(actual[i]))
      return ::testing::AssertionFailure() << what << ": element " << i << " is " << actual[i]
                                           << " (unwritten or non-finite), expected " << expected[i];
    max_ref = std::max(max_ref, std::fabs(static_cast<double>(expected[i])));
    double err = std::fabs(static_cast<double>(actual[i]) - expected[i]);
    if (err > max_err) {
      max_err = err;
      worst = i;
    }
  }
  double bound = tolerance * std::max(1.0, max_ref);
  std::printf("[error] %-48s max|gpu-ref| = %.3g (max|ref| = %.3g, bound %.3g)\n", what.c_str(), max_err, max_ref,
              bound);
  if (max_err <= bound) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << what << ": max error " << max_err << " at element " << worst << " (gpu "
                                       << actual[worst] << ", ref " << expected[worst] << ") exceeds " << bound;
}

void GpuTest::SetUp() { messages_before_ = gpu().validation_message_count(); }

void GpuTest::TearDown() {
  size_t now = gpu().validation_message_count();
  EXPECT_EQ(now, messages_before_) << "the Vulkan validation layer reported " << (now - messages_before_)
                                   << " message(s) during this test (printed above)";
}

}  // namespace vkdps::testing
