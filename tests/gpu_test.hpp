// Shared test scaffolding: one GpuContext per test binary with the Khronos
// validation layer on (a test that makes it report anything fails), device
// buffers poisoned with NaN so unwritten outputs fail, and the parity check
// used by every op test.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "ops/op_context.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::testing {

GpuContext& gpu();

// A device buffer holding float32 values, with its span.
struct DeviceArray {
  vk::Buffer buffer;
  size_t count = 0;
  ops::DeviceSpan span() const { return {buffer.handle(), 0, count}; }
};

DeviceArray upload(const std::vector<float>& values);
// Filled with NaN so that any element a shader fails to write is caught.
DeviceArray poisoned(size_t count);
std::vector<float> download(const DeviceArray& array);

std::vector<float> random_values(size_t count, std::mt19937& rng, float lo = -1.0f, float hi = 1.0f);

// Records with `record`, submits once and waits.
template <typename F>
void run_ops(F&& record) {
  vk::CommandRecorder recorder(gpu().device());
  ops::OpContext ctx{gpu().device(), gpu().pipelines(), recorder};
  recorder.begin();
  record(ctx);
  recorder.submit_and_wait();
}

// Passes when max |actual - expected| <= tolerance * max(1, max |expected|) and
// every value is finite; prints the observed error either way.
::testing::AssertionResult matches_reference(const std::vector<float>& actual, const std::vector<float>& expected,
                                             const std::string& what, double tolerance = 1e-4);

// Fails the current test if the validation layer reported anything during it.
class GpuTest : public ::testing::Test {
 protected:
  void SetUp() override;
  void TearDown() override;

 private:
  size_t messages_before_ = 0;
};

}  // namespace vkdps::testing
