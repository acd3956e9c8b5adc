// Faults and limits: a forward too large for the device is refused before any
// allocation with a message saying what fits; injected device/host allocation
// failures and VK_ERROR_DEVICE_LOST surface as vkdps::Error at every point of a
// forward, leak no device memory, and leave the context (and a second engine
// on it) working.
#include <cmath>

#include "gpu_test.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "random_weights.hpp"
#include "vk/fault_injection.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct SmallScene {
  std::vector<uint8_t> ref, src;
  net::DpsnetInput input;
};

SmallScene small_scene(int w, int h, int labels) {
  SmallScene s;
  s.ref.resize(static_cast<size_t>(w) * h * 3);
  s.src.resize(s.ref.size());
  for (size_t i = 0; i < s.ref.size(); ++i) {
    s.ref[i] = static_cast<uint8_t>((i * 7919) % 251);
    s.src[i] = static_cast<uint8_t>((i * 7907) % 241);
  }
  std::array<double, 9> K = {0.9 * w, 0, w / 2.0, 0, 0.9 * w, h / 2.0, 0, 0, 1};
  s.input.reference = {};
  s.input.reference.width = w;
  s.input.reference.height = h;
  s.input.reference.rgb = s.ref.data();
  s.input.reference.K = K;
  s.input.reference.pose = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  net::ViewInput source = s.input.reference;
  source.rgb = s.src.data();
  source.pose[3] = -0.1;
  s.input.sources.push_back(source);
  s.input.labels = labels;
  return s;
}

class FaultTest : public GpuTest {
 protected:
  void TearDown() override {
    vk::disarm_faults();
    GpuTest::TearDown();
  }
};

TEST_F(FaultTest, OversizedForwardIsRefusedBeforeAllocating) {
  static WeightsFile weights = random_dpsnet_weights(1);
  net::DeviceWeights device_weights(gpu(), weights);
  net::DpsnetVulkan net(gpu(), device_weights);
  const size_t before = gpu().allocator().allocated_bytes();
  std::vector<uint8_t> big(1600u * 1200u * 3, 128);
  SmallScene s = small_scene(1600, 1200, 64);
  s.input.reference.rgb = s.input.sources[0].rgb = big.data();
  try {
    net.run(s.input);
    FAIL() << "a 1600x1200 forward with 64 labels cannot fit lavapipe's 2 GiB heap";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::LimitExceeded);
    const std::string message = e.what();
    std::printf("[refused] %s\n", message.c_str());
    for (const char* part : {"needs", "MiB", "heap", "at most", "labels fit", "--size"})
      EXPECT_NE(message.find(part), std::string::npos) << part;
  }
  EXPECT_EQ(gpu().allocator().allocated_bytes(), before) << "nothing may be allocated for a refused forward";
}

// Arms `fault` at its 1st, 2nd, ... occurrence until a forward gets through
// unharmed; every failing forward must throw `code` and release its memory,
// and the next unarmed forward must give the reference result.
void fail_everywhere(vk::Fault fault, ErrorCode code) {
  static WeightsFile weights = random_dpsnet_weights(2);
  net::DeviceWeights device_weights(gpu(), weights);
  net::DpsnetVulkan net(gpu(), device_weights), second(gpu(), device_weights);
  SmallScene s = small_scene(128, 128, 4);
  const auto want = net.run(s.input).depth;
  const size_t baseline = gpu().allocator().allocated_bytes();
  int failures = 0;
  for (int k = 1; k < 200; ++k) {
    vk::arm_fault(fault, k);
    bool failed = false;
    try {
      net.run(s.input);
    } catch (const Error& e) {
      failed = true;
      EXPECT_EQ(e.code(), code) << e.what();
    }
    vk::disarm_faults();
    if (!failed) break;
    ++failures;
    EXPECT_LE(gpu().allocator().allocated_bytes(), baseline) << "device memory leaked by failure " << k;
    // A second engine on the same device is unaffected.
    if (k == 1) {
      EXPECT_EQ(second.run(s.input).depth, want) << "after failure " << k;
    }
  }
  EXPECT_GT(failures, 0) << "the fault never fired";
  std::printf("[faults] %d injection points, each failed cleanly\n", failures);
  EXPECT_EQ(net.run(s.input).depth, want);
}

TEST_F(FaultTest, DeviceAllocationFailures) { fail_everywhere(vk::Fault::DeviceAllocation, ErrorCode::OutOfMemory); }

TEST_F(FaultTest, HostAllocationFailures) { fail_everywhere(vk::Fault::HostAllocation, ErrorCode::OutOfMemory); }

TEST_F(FaultTest, DeviceLost) { fail_everywhere(vk::Fault::DeviceLost, ErrorCode::DeviceLost); }

}  // namespace
}  // namespace vkdps::testing
