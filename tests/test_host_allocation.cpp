// The promise of vkdps/vkdps.hpp that exhausted host memory surfaces as
// vkdps::Error(ErrorCode::OutOfMemory) and that no other exception leaves a
// vkdps call: each entry point is called with its k-th host allocation
// failing, for k = 1, 2, ... until a call makes fewer than k, and must either
// succeed or throw that Error; afterwards the objects must still work.
//
// This binary replaces the global operator new / delete (every variant) with
// versions over malloc / free that can be armed to fail one allocation.
#include <execinfo.h>
#include <gtest/gtest.h>
#include <link.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <vector>

#include "net/random_weights.hpp"
#include "vkdps/vkdps.hpp"

namespace {

// Which allocations may fail. The Vulkan loader, the validation layer and the
// driver (lavapipe, whose LLVM is built without exceptions, so a failed new
// there aborts) call this operator new too, through symbol interposition and
// on the same thread as vkdps; their handling of host memory is theirs, not
// what this test checks. So an allocation is failed only if every frame of its
// stack lies in this executable (the test, gtest and the statically linked
// vkdps), libstdc++, libc or libgcc_s (or the sanitizer runtimes, see below):
// vkdps's own allocations, and the ones the standard library makes for it. The executable code of those objects is
// collected once at start-up (they are all loaded by then; anything dlopen'ed
// later is the Vulkan stack's), which makes the check a few comparisons per
// frame instead of a dladdr() each.
struct CodeRange {
  uintptr_t begin, end;
};
constexpr int kMaxRanges = 32;
CodeRange g_ranges[kMaxRanges];
int g_range_count = 0;

bool is_vkdps_side(const char* path) {
  if (*path == '\0') return true;  // the executable, the one object dl_iterate_phdr() leaves unnamed
  const char* slash = std::strrchr(path, '/');
  const char* name = slash ? slash + 1 : path;
  // The sanitizer runtimes too: under ASan, backtrace() itself is intercepted,
  // so its interceptor is a frame of every stack.
  for (const char* prefix : {"libstdc++.so", "libc.so", "libgcc_s.so", "libasan.so", "libubsan.so"})
    if (std::strncmp(name, prefix, std::strlen(prefix)) == 0) return true;
  return false;
}

int collect_ranges(dl_phdr_info* info, size_t, void*) {
  if (!is_vkdps_side(info->dlpi_name)) return 0;
  for (int i = 0; i < info->dlpi_phnum && g_range_count < kMaxRanges; ++i) {
    const ElfW(Phdr)& segment = info->dlpi_phdr[i];
    if (segment.p_type == PT_LOAD && (segment.p_flags & PF_X) != 0)
      g_ranges[g_range_count++] = {info->dlpi_addr + segment.p_vaddr,
                                   info->dlpi_addr + segment.p_vaddr + segment.p_memsz};
  }
  return 0;
}

bool in_vkdps_side(void* address) {
  const auto a = reinterpret_cast<uintptr_t>(address);
  for (int i = 0; i < g_range_count; ++i)
    if (a >= g_ranges[i].begin && a < g_ranges[i].end) return true;
  return false;
}

// The injection state is per thread: only the thread that armed it fails an
// allocation. vkdps compiles pipelines on worker threads (vk::PipelineCache),
// where an exception is kept for the recording thread to rethrow, and the
// driver runs threads of its own; an injected failure there would make the
// count k depend on scheduling.
thread_local bool t_armed = false;
thread_local bool t_inside = false;  // backtrace() below allocates: those allocations never fail
thread_local long t_target = 0;      // fail the t_target-th eligible allocation ...
thread_local long t_seen = 0;        // ... counting these
thread_local bool t_injected = false;

// A stack this deep is not vkdps's; treating it as ineligible keeps a
// truncated stack from hiding a driver frame.
constexpr int kMaxFrames = 256;

bool allocated_by_vkdps() {
  void* frames[kMaxFrames];
  const int count = backtrace(frames, kMaxFrames);
  if (count == kMaxFrames) return false;
  for (int i = 0; i < count; ++i)
    if (!in_vkdps_side(frames[i])) return false;
  return true;
}

bool inject_failure() {
  if (!t_armed || t_inside) return false;
  t_inside = true;
  const bool eligible = allocated_by_vkdps();
  t_inside = false;
  if (!eligible || ++t_seen != t_target) return false;
  t_armed = false;  // one failure: later allocations succeed again
  t_injected = true;
  return true;
}

void* allocate(std::size_t size, std::size_t alignment) noexcept {
  if (inject_failure()) return nullptr;
  if (size == 0) size = 1;
  if (alignment <= alignof(std::max_align_t)) return std::malloc(size);
  void* p = nullptr;
  return posix_memalign(&p, alignment, size) == 0 ? p : nullptr;
}

void* allocate_or_throw(std::size_t size, std::size_t alignment) {
  void* p = allocate(size, alignment);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

// At start-up: the code ranges, and a first backtrace(), which loads libgcc_s
// (allocating) and must not do so inside an armed allocation.
const bool g_initialised = [] {
  dl_iterate_phdr(collect_ranges, nullptr);
  void* frame[1];
  backtrace(frame, 1);
  return true;
}();

}  // namespace

void* operator new(std::size_t size) { return allocate_or_throw(size, 0); }
void* operator new[](std::size_t size) { return allocate_or_throw(size, 0); }
void* operator new(std::size_t size, std::align_val_t a) { return allocate_or_throw(size, static_cast<size_t>(a)); }
void* operator new[](std::size_t size, std::align_val_t a) { return allocate_or_throw(size, static_cast<size_t>(a)); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return allocate(size, 0); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return allocate(size, 0); }
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return allocate(size, static_cast<size_t>(a));
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return allocate(size, static_cast<size_t>(a));
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }

namespace vkdps::testing {
namespace {

// The k visited: every one up to `dense`, then every `step`-th, for the calls
// that make thousands of allocations, where visiting every k (each call a
// forward on lavapipe, or a weights file read and checked) would take minutes.
// The steps are prime so that, over the many tensors, layers or dispatches a
// call handles alike, they land on each of the allocations one of them makes.
struct Stride {
  long dense = 1 << 30;
  long step = 1;
  long next(long k) const { return k < dense ? k + 1 : k + step; }
};
// Weights::load: about 2000 allocations, 30 ms a call.
constexpr Stride kSampled{128, 31};
// run(), submit() and record(): about 4000 allocations, 30-40 ms a call; densely
// the first forward's setup (workspace, pipelines, feature cache). DPSNet's
// DepthEstimator(), which records a forward to create its pipelines: about 8400,
// 190 ms a call.
constexpr Stride kForwardStride{128, 61};

template <typename Call, typename After>
void sweep(const char* what, Call&& call, After&& after, Stride stride = {}) {
  long injected = 0;     // calls that had an allocation failed
  long allocations = 0;  // eligible allocations of the last call, which none reached
  for (long k = 1;; k = stride.next(k)) {
    t_seen = 0;
    t_injected = false;
    t_target = k;
    t_armed = true;
    // Kept, not inspected, until disarmed: looking at it allocates.
    std::exception_ptr error;
    try {
      call();
    } catch (...) {
      error = std::current_exception();
    }
    t_armed = false;
    if (error) {
      try {
        std::rethrow_exception(error);
      } catch (const Error& e) {
        if (e.code() != ErrorCode::OutOfMemory || !t_injected)
          ADD_FAILURE() << what << " with allocation " << k << " failing threw vkdps::Error(" << to_string(e.code())
                        << ") " << (t_injected ? "" : "without an injected failure") << ": " << e.what();
      } catch (const std::exception& e) {
        ADD_FAILURE() << what << " with allocation " << k << " failing threw " << typeid(e).name() << ": " << e.what();
      } catch (...) {
        ADD_FAILURE() << what << " with allocation " << k << " failing threw a non-std exception";
      }
    }
    if (!t_injected) {
      allocations = t_seen;
      if (!error) after(false);
      break;
    }
    ++injected;
    after(error != nullptr);
    if (::testing::Test::HasFailure()) break;
  }
  std::printf("%s: %ld calls with a failed allocation, %ld allocations in a complete call\n", what, injected,
              allocations);
  EXPECT_GT(injected, 0) << what << ": no allocation was failed, so nothing was tested";
}

void nothing_to_check(bool) {}

struct Views {
  static constexpr int w = 128, h = 128;
  std::vector<uint8_t> ref, src;
  DepthRequest request;
};

// The smallest request DPSNet takes: 128x128, two labels.
Views make_views() {
  Views v;
  v.ref.resize(Views::w * Views::h * 3);
  v.src.resize(v.ref.size());
  for (size_t i = 0; i < v.ref.size(); ++i) {
    v.ref[i] = static_cast<uint8_t>((i * 7919) % 251);
    v.src[i] = static_cast<uint8_t>((i * 7907) % 241);
  }
  const double f = 100;
  v.request.reference = {{Views::w, Views::h, v.ref.data()},
                         {{f, 0, 64, 0, f, 64, 0, 0, 1}, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}}};
  v.request.sources.push_back(
      {{Views::w, Views::h, v.src.data()}, {v.request.reference.camera.K, {1, 0, 0, -0.1, 0, 1, 0, 0, 0, 0, 1, 0}}});
  v.request.labels = 2;
  return v;
}

class HostAllocation : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    path_ =
        (std::filesystem::temp_directory_path() / ("vkdps_alloc_" + std::to_string(::getpid()) + ".vkdpsw")).string();
    WeightsFile::save(path_, WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  }
  static void TearDownTestSuite() { std::filesystem::remove(path_); }
  static std::string path_;
};
std::string HostAllocation::path_;

TEST_F(HostAllocation, ListDevices) {
  std::vector<DeviceInfo> devices;
  sweep(
      "Context::list_devices", [&] { devices = Context::list_devices(); }, nothing_to_check);
  EXPECT_FALSE(devices.empty());
}

TEST_F(HostAllocation, WeightsLoad) {
  std::shared_ptr<const Weights> weights;
  sweep(
      "Weights::load", [&] { weights = Weights::load(path_); },
      [&](bool threw) {
        EXPECT_EQ(weights == nullptr, threw);
        weights.reset();
      },
      kSampled);
}

TEST_F(HostAllocation, ContextConstruction) {
  std::optional<Context> context;
  sweep(
      "Context()", [&] { context.emplace(); },
      [&](bool threw) {
        EXPECT_EQ(context.has_value(), !threw);
        if (context) {
          EXPECT_TRUE(context->validation_enabled());
        }
        context.reset();
      });
}

// The depth of the request from a context and estimator of its own, which no
// failure has touched.
std::vector<float> untouched_depth(const std::shared_ptr<const Weights>& weights, const DepthRequest& request) {
  return DepthEstimator(std::make_shared<Context>(), weights).run(request).depth.values;
}

TEST_F(HostAllocation, EstimatorConstruction) {
  auto context = std::make_shared<Context>();
  auto weights = Weights::load(path_);
  std::optional<DepthEstimator> estimator;
  sweep(
      "DepthEstimator()", [&] { estimator.emplace(context, weights); },
      [&](bool threw) {
        EXPECT_EQ(estimator.has_value(), !threw);
        estimator.reset();
      },
      kForwardStride);
  // The context and the weights (their device copy, the pipeline cache) still work.
  Views v = make_views();
  EXPECT_EQ(DepthEstimator(context, weights).run(v.request).depth.values, untouched_depth(weights, v.request));
}

TEST_F(HostAllocation, ClassicConstructionAndRun) {
  auto context = std::make_shared<Context>();
  std::optional<DepthEstimator> estimator;
  sweep(
      "DepthEstimator::classic", [&] { estimator.emplace(DepthEstimator::classic(context)); },
      [&](bool threw) {
        EXPECT_EQ(estimator.has_value(), !threw);
        if (!threw) estimator.reset();
      });
  estimator.emplace(DepthEstimator::classic(context));
  Views v = make_views();
  const std::vector<float> want = DepthEstimator::classic(std::make_shared<Context>()).run(v.request).depth.values;
  std::optional<DepthResult> result;
  sweep(
      "DepthEstimator::run (classic)", [&] { result = estimator->run(v.request); },
      [&](bool threw) {
        if (!threw) {
          EXPECT_EQ(result->depth.values, want);
        }
        result.reset();
      });
}

TEST_F(HostAllocation, Run) {
  auto weights = Weights::load(path_);
  Views v = make_views();
  const std::vector<float> want = untouched_depth(weights, v.request);
  DepthEstimator estimator(std::make_shared<Context>(), weights);
  std::optional<DepthResult> result;
  sweep(
      "DepthEstimator::run", [&] { result = estimator.run(v.request); },
      [&](bool threw) {
        if (!threw) {
          EXPECT_EQ(result->depth.values, want);
        }
        result.reset();
      },
      kForwardStride);
  // A failed run leaves the estimator ready for the next one.
  EXPECT_EQ(estimator.run(v.request).depth.values, want);
}

TEST_F(HostAllocation, SubmitAndWait) {
  auto weights = Weights::load(path_);
  Views v = make_views();
  const std::vector<float> want = untouched_depth(weights, v.request);
  DepthEstimator estimator(std::make_shared<Context>(), weights);
  std::optional<Submission> submission;
  sweep(
      "DepthEstimator::submit", [&] { submission.emplace(estimator.submit(v.request)); },
      [&](bool threw) {
        EXPECT_EQ(submission.has_value(), !threw);
        if (!threw) {
          EXPECT_EQ(submission->wait().depth.values, want);
        }
        submission.reset();
      },
      kForwardStride);
  // Each call waits for a submission made unarmed before it (in the check after the last call).
  submission.emplace(estimator.submit(v.request));
  std::optional<DepthResult> result;
  sweep(
      "Submission::wait", [&] { result = submission->wait(); },
      [&](bool threw) {
        if (!threw) {
          EXPECT_EQ(result->depth.values, want);
        }
        result.reset();
        submission.emplace(estimator.submit(v.request));
      });
  EXPECT_EQ(submission->wait().depth.values, want);
}

// An application's own instance, device, queue and command pool, for a
// Context made with ExternalVulkan and for record(): the smallest such
// application, with the validation layer when the tests ask for it.
class Application {
 public:
  Application() {
    VkApplicationInfo app_info{VK_STRUCTURE_TYPE_APPLICATION_INFO};
    app_info.apiVersion = VK_API_VERSION_1_1;  // the least vkdps needs (ExternalVulkan); its shaders are SPIR-V 1.3
    VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
    info.pApplicationInfo = &app_info;
    const char* validation = "VK_LAYER_KHRONOS_validation";
    const char* env = std::getenv("VKDPS_VALIDATION");
    if (env != nullptr && std::string(env) == "1") {
      info.enabledLayerCount = 1;
      info.ppEnabledLayerNames = &validation;
    }
    check(vkCreateInstance(&info, nullptr, &external.instance), "vkCreateInstance");
    uint32_t count = 0;
    vkEnumeratePhysicalDevices(external.instance, &count, nullptr);
    std::vector<VkPhysicalDevice> devices(count);
    vkEnumeratePhysicalDevices(external.instance, &count, devices.data());
    const char* wanted = std::getenv("VKDPS_DEVICE");
    for (VkPhysicalDevice d : devices) {
      VkPhysicalDeviceProperties p;
      vkGetPhysicalDeviceProperties(d, &p);
      if (external.physical_device == VK_NULL_HANDLE || (wanted != nullptr && std::strstr(p.deviceName, wanted)))
        external.physical_device = d;
    }
    if (external.physical_device == VK_NULL_HANDLE) throw std::runtime_error("no Vulkan device");
    uint32_t families = 0;
    vkGetPhysicalDeviceQueueFamilyProperties(external.physical_device, &families, nullptr);
    std::vector<VkQueueFamilyProperties> props(families);
    vkGetPhysicalDeviceQueueFamilyProperties(external.physical_device, &families, props.data());
    while (external.queue_family_index < families &&
           (props[external.queue_family_index].queueFlags & VK_QUEUE_COMPUTE_BIT) == 0)
      ++external.queue_family_index;
    const float priority = 1.0f;
    VkDeviceQueueCreateInfo queue_info{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    queue_info.queueFamilyIndex = external.queue_family_index;
    queue_info.queueCount = 1;
    queue_info.pQueuePriorities = &priority;
    VkDeviceCreateInfo device_info{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    device_info.queueCreateInfoCount = 1;
    device_info.pQueueCreateInfos = &queue_info;
    check(vkCreateDevice(external.physical_device, &device_info, nullptr, &external.device), "vkCreateDevice");
    vkGetDeviceQueue(external.device, external.queue_family_index, 0, &external.queue);
    VkCommandPoolCreateInfo pool_info{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pool_info.queueFamilyIndex = external.queue_family_index;
    check(vkCreateCommandPool(external.device, &pool_info, nullptr, &pool_), "vkCreateCommandPool");
    VkFenceCreateInfo fence_info{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    check(vkCreateFence(external.device, &fence_info, nullptr, &fence_), "vkCreateFence");
    external.get_instance_proc_addr = &vkGetInstanceProcAddr;
  }
  ~Application() {
    vkDestroyFence(external.device, fence_, nullptr);
    vkDestroyCommandPool(external.device, pool_, nullptr);
    vkDestroyDevice(external.device, nullptr);
    vkDestroyInstance(external.instance, nullptr);
  }
  Application(const Application&) = delete;
  Application& operator=(const Application&) = delete;

  // A command buffer in the recording state.
  VkCommandBuffer begin() {
    VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    alloc.commandPool = pool_;
    alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    alloc.commandBufferCount = 1;
    VkCommandBuffer cmd = VK_NULL_HANDLE;
    check(vkAllocateCommandBuffers(external.device, &alloc, &cmd), "vkAllocateCommandBuffers");
    VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
    check(vkBeginCommandBuffer(cmd, &begin), "vkBeginCommandBuffer");
    return cmd;
  }
  void submit_and_wait(VkCommandBuffer cmd) {
    check(vkEndCommandBuffer(cmd), "vkEndCommandBuffer");
    VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
    submit.commandBufferCount = 1;
    submit.pCommandBuffers = &cmd;
    check(vkQueueSubmit(external.queue, 1, &submit, fence_), "vkQueueSubmit");
    check(vkWaitForFences(external.device, 1, &fence_, VK_TRUE, UINT64_MAX), "vkWaitForFences");
    check(vkResetFences(external.device, 1, &fence_), "vkResetFences");
    discard(cmd);
  }
  // A command buffer that is not submitted, e.g. one whose recording failed.
  void discard(VkCommandBuffer cmd) { vkFreeCommandBuffers(external.device, pool_, 1, &cmd); }

  ExternalVulkan external;

 private:
  static void check(VkResult result, const char* what) {
    if (result != VK_SUCCESS) throw std::runtime_error(std::string(what) + " failed: " + std::to_string(result));
  }
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkFence fence_ = VK_NULL_HANDLE;
};

TEST_F(HostAllocation, ExternalContextConstruction) {
  Application app;
  std::optional<Context> context;
  sweep(
      "Context(ExternalVulkan)", [&] { context.emplace(app.external); },
      [&](bool threw) {
        EXPECT_EQ(context.has_value(), !threw);
        context.reset();
      });
}

TEST_F(HostAllocation, RecordAndCollect) {
  auto weights = Weights::load(path_);
  Views v = make_views();
  const std::vector<float> want = untouched_depth(weights, v.request);
  Application app;
  {
    DepthEstimator estimator(std::make_shared<Context>(app.external), weights);
    // Each call records into a command buffer begun unarmed before it; the
    // check after a call that threw discards it.
    VkCommandBuffer cmd = app.begin();
    sweep(
        "DepthEstimator::record", [&] { estimator.record(cmd, v.request); },
        [&](bool threw) {
          if (threw) {
            app.discard(cmd);
          } else {
            app.submit_and_wait(cmd);
            EXPECT_EQ(estimator.collect().depth.values, want);
          }
          cmd = app.begin();
        },
        kForwardStride);
    app.discard(cmd);
    // Each call collects a forward recorded and executed unarmed before it.
    auto execute = [&] {
      VkCommandBuffer forward = app.begin();
      estimator.record(forward, v.request);
      app.submit_and_wait(forward);
    };
    execute();
    std::optional<DepthResult> result;
    sweep(
        "DepthEstimator::collect", [&] { result = estimator.collect(); },
        [&](bool threw) {
          if (!threw) {
            EXPECT_EQ(result->depth.values, want);
          }
          result.reset();
          execute();
        });
    EXPECT_EQ(estimator.collect().depth.values, want);
  }  // vkdps's objects go before the application's device
}

}  // namespace
}  // namespace vkdps::testing
