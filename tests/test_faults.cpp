// Faults and limits: a forward too large for the device is refused before any
// allocation with a message saying what fits; injected device/host allocation
// failures and VK_ERROR_DEVICE_LOST surface as vkdps::Error at every point of a
// forward, leak no device memory, and leave the context (and a second engine
// on it) working.
#include <cctype>
#include <cmath>
#include <set>
#include <string>

#include "gpu_test.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "ops/op_context.hpp"
#include "ops/copy_strided.hpp"
#include "net/random_weights.hpp"
#include "shaders/copy_strided.hpp"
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
  static WeightsFile weights = net::random_dpsnet_weights(1);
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
    for (const char* part : {"needs", "MiB", "heap", "at most", "labels fit", "about", " does"})
      EXPECT_NE(message.find(part), std::string::npos) << part;
    EXPECT_EQ(message.find("--"), std::string::npos) << "the library does not know the CLI's flags";
  }
  EXPECT_EQ(gpu().allocator().allocated_bytes(), before) << "nothing may be allocated for a refused forward";
}

// The Vulkan call named in a failure's message ("vkCreateFence failed: ..."),
// or "" when it names none (device allocations name their size instead).
std::string failed_call(const std::string& message) {
  const auto start = message.find("vk");
  if (start == std::string::npos) return "";
  auto end = start;
  while (end < message.size() && std::isalnum(static_cast<unsigned char>(message[end]))) ++end;
  return message.substr(start, end - start);
}

// Arms `fault` at its 1st, 2nd, ... occurrence until a forward gets through
// unharmed; every failing forward must throw `code` and release its memory, the
// first forward the fault does not reach must give the reference depth, and so
// must the next one. Each forward runs on a fresh engine with stage timings, so
// that its command pool, command buffer, fence, descriptor pools and query pool
// are created inside the armed forward. Returns the Vulkan calls that failed.
std::set<std::string> fail_everywhere(vk::Fault fault, ErrorCode code) {
  static WeightsFile weights = net::random_dpsnet_weights(2);
  net::DeviceWeights device_weights(gpu(), weights);
  net::DpsnetOptions options;
  options.stage_timings = true;
  SmallScene s = small_scene(128, 128, 4);
  const auto want = net::DpsnetVulkan(gpu(), device_weights).run(s.input, options).depth;
  net::DpsnetVulkan second(gpu(), device_weights);
  const size_t baseline = gpu().allocator().allocated_bytes();
  std::set<std::string> calls;
  int failures = 0;
  bool got_through = false;
  for (int k = 1; k < 2000 && !got_through; ++k) {
    net::DpsnetVulkan engine(gpu(), device_weights);
    vk::arm_fault(fault, k);
    try {
      const auto depth = engine.run(s.input, options).depth;
      got_through = true;
      EXPECT_EQ(depth, want) << "the first forward past every injection point (" << k - 1 << ")";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), code) << e.what();
      if (!failed_call(e.what()).empty()) calls.insert(failed_call(e.what()));
      ++failures;
    }
    vk::disarm_faults();
    if (got_through) break;
    EXPECT_LE(gpu().allocator().allocated_bytes(), baseline) << "device memory leaked by failure " << k;
    // A second engine on the same device is unaffected.
    if (k == 1) {
      EXPECT_EQ(second.run(s.input, options).depth, want) << "after failure " << k;
    }
  }
  EXPECT_TRUE(got_through) << "no forward got through after " << failures << " injected failures";
  EXPECT_GT(failures, 0) << "the fault never fired";
  std::string names;
  for (const auto& call : calls) names += " " + call;
  std::printf("[faults] %d injection points, each failed cleanly; calls failed:%s\n", failures, names.c_str());
  EXPECT_EQ(net::DpsnetVulkan(gpu(), device_weights).run(s.input, options).depth, want);
  return calls;
}

void expect_calls(const std::set<std::string>& failed, std::initializer_list<const char*> expected) {
  for (const char* call : expected) EXPECT_TRUE(failed.count(call)) << call << " was never made to fail";
}

TEST_F(FaultTest, DeviceAllocationFailures) { fail_everywhere(vk::Fault::DeviceAllocation, ErrorCode::OutOfMemory); }

TEST_F(FaultTest, HostAllocationFailures) {
  expect_calls(fail_everywhere(vk::Fault::HostAllocation, ErrorCode::OutOfMemory),
               {"vkCreateBuffer", "vkCreateBufferView", "vkCreateDescriptorPool", "vkAllocateDescriptorSets",
                "vkCreateCommandPool", "vkAllocateCommandBuffers", "vkCreateFence", "vkCreateQueryPool"});
}

TEST_F(FaultTest, DeviceLost) { fail_everywhere(vk::Fault::DeviceLost, ErrorCode::DeviceLost); }

// Pipelines are created once per context and then cached, so a forward on the
// suite's context never creates one: here a fresh pipeline cache records one
// op, with host-object failures injected at every point until it gets through.
// The pipeline is made and waited for before the op records: the shader module
// and the pipeline are created on a worker thread, and while the op's recording
// ran beside them the host allocations of the two threads interleaved, so which
// call the k-th allocation hit changed from run to run (under the sanitizers,
// vkCreateShaderModule was at times never the one).
TEST_F(FaultTest, PipelineCreationFailures) {
  std::mt19937 rng(4);
  const auto src = random_values(500, rng);
  DeviceArray s = upload(src);
  std::set<std::string> calls;
  int failures = 0;
  bool got_through = false;
  for (int k = 1; k < 100 && !got_through; ++k) {
    DeviceArray d = poisoned(src.size());
    vk::arm_fault(vk::Fault::HostAllocation, k);
    try {
      vk::PipelineCache pipelines(gpu().device());
      pipelines.get<shaders::copy_strided>().handle();  // the one record_copy_strided gets
      vk::CommandRecorder recorder(gpu().device());
      ops::OpContext ctx{gpu().device(), pipelines, recorder};
      recorder.begin();
      ops::record_copy_strided(ctx, s.span(), d.span(), src.size(), 1, 0, 0);
      recorder.submit_and_wait();
      got_through = true;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::OutOfMemory) << e.what();
      calls.insert(failed_call(e.what()));
      ++failures;
    }
    vk::disarm_faults();
    if (got_through) {
      EXPECT_EQ(download(d), src) << "the first recording past every injection point";
    }
  }
  EXPECT_TRUE(got_through);
  expect_calls(calls, {"vkCreatePipelineCache", "vkCreateDescriptorSetLayout", "vkCreatePipelineLayout",
                       "vkCreateShaderModule", "vkCreateComputePipelines"});
}

// Pipelines compile on the cache's worker threads while recording goes on, so a
// compilation's failure reaches the caller at submit: the recording that binds
// the pipeline throws there, with the failed call named, and submits nothing;
// the next get() of that pipeline compiles it anew.
TEST_F(FaultTest, PipelineCompileFailureSurfacesAtSubmitAndIsRetried) {
  std::mt19937 rng(5);
  const auto src = random_values(300, rng);
  DeviceArray s = upload(src), d = poisoned(src.size());
  vk::PipelineCache pipelines(gpu().device());
  vk::CommandRecorder recorder(gpu().device());
  ops::OpContext ctx{gpu().device(), pipelines, recorder};

  // Host objects made from here on: the set layout and the pipeline layout (in get()), then
  // the shader module, on a worker thread; handle() waits for it.
  vk::arm_fault(vk::Fault::HostAllocation, 3);
  const vk::ComputePipeline& failing = pipelines.get<shaders::copy_strided>();
  try {
    failing.handle();
    ADD_FAILURE() << "the shader module's creation was to fail";
  } catch (const Error& e) {
    EXPECT_EQ(failed_call(e.what()), "vkCreateShaderModule") << e.what();
  }
  vk::disarm_faults();
  recorder.begin();
  const vk::BufferBinding bindings[] = {ops::bind_span(gpu().device(), s.span(), false).binding,
                                        ops::bind_span(gpu().device(), d.span(), true).binding};
  const std::vector<uint8_t> push(failing.push_constant_bytes());
  recorder.dispatch(failing, bindings, push.data(), static_cast<uint32_t>(push.size()), 1, 1, 1);  // recording goes on
  try {
    recorder.submit_and_wait();
    ADD_FAILURE() << "a recording binding a pipeline that failed to compile was submitted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::OutOfMemory) << e.what();
    EXPECT_EQ(failed_call(e.what()), "vkCreateShaderModule") << e.what();
    EXPECT_NE(std::string(e.what()).find("copy_strided"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(recorder.finished());
  bool untouched = true;
  for (float v : download(d)) untouched &= std::isnan(v);  // poisoned() fills with NaN
  EXPECT_TRUE(untouched) << "nothing may have run";

  recorder.begin();
  ops::record_copy_strided(ctx, s.span(), d.span(), src.size(), 1, 0, 0);
  recorder.submit_and_wait();
  EXPECT_EQ(download(d), src) << "the pipeline is compiled anew after its failure";
  EXPECT_EQ(pipelines.size(), 1u);
}

}  // namespace
}  // namespace vkdps::testing
