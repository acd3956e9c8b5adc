// The public API over the internal runtime: Context wraps GpuContext, Weights
// holds a validated WeightsFile, DepthEstimator runs one api::DepthMethod.
#include "vkdps/vkdps.hpp"

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <map>
#include <mutex>

#include "util/bounded_file.hpp"
#include "api/depth_method.hpp"
#include "net/conv_tuning.hpp"
#include "net/device_weights.hpp"
#include "net/dpsnet_weights.hpp"
#include "runtime/gpu_context.hpp"
#include "weights/checkpoint_conversion.hpp"
#include "weights/torch_checkpoint.hpp"
#include "weights/weights_file.hpp"

namespace vkdps {
namespace {

[[noreturn]] void throw_host_memory_exhausted() { throw Error(ErrorCode::OutOfMemory, "host memory exhausted"); }

// Host allocation failures inside the library surface as vkdps::Error like
// every other failure (the constructors do the same with a function-try-block).
template <typename F>
auto host_memory_guard(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    throw_host_memory_exhausted();
  }
}

DeviceInfo to_info(const vk::PhysicalDeviceInfo& d) {
  return {d.index, d.name, d.type, d.driver, d.device_local_bytes};
}

}  // namespace

Context::Context(const ContextOptions& options) try {
  GpuContextOptions gpu_options;
  gpu_options.device = options.device;
  // VKDPS_VALIDATION=1 turns the layer on for programs that do not expose the option (the tests set it).
  const char* env = std::getenv("VKDPS_VALIDATION");
  gpu_options.validation = options.validation || (env != nullptr && std::string(env) == "1");
  // VKDPS_SYNC_VALIDATION=1 adds synchronization validation (hazards between dispatches).
  const char* sync = std::getenv("VKDPS_SYNC_VALIDATION");
  gpu_options.sync_validation = sync != nullptr && std::string(sync) == "1";
  gpu_options.validation = gpu_options.validation || gpu_options.sync_validation;
  gpu_options.lavapipe_workload =
      options.method == Method::Dpsnet ? vk::LavapipeWorkload::Convolutions : vk::LavapipeWorkload::Gathers;
  gpu_ = std::make_unique<GpuContext>(gpu_options);
  info_ = to_info(gpu_->device().info());
} catch (const std::bad_alloc&) {
  throw_host_memory_exhausted();
}

Context::Context(const ExternalVulkan& external) try {
  if (external.get_instance_proc_addr != nullptr && external.get_instance_proc_addr != &vkGetInstanceProcAddr)
    throw Error(ErrorCode::InvalidArgument,
                "vkdps calls Vulkan through the system loader (libvulkan.so.1); the given vkGetInstanceProcAddr "
                "is another loader's or a layer's");
  AdoptedVulkan adopted{external.instance, external.physical_device, external.device, external.queue,
                        external.queue_family_index};
  gpu_ = std::make_unique<GpuContext>(adopted);
  info_ = to_info(gpu_->device().info());
} catch (const std::bad_alloc&) {
  throw_host_memory_exhausted();
}

Context::~Context() = default;

std::vector<DeviceInfo> Context::list_devices() {
  return host_memory_guard([] {
    vk::Instance instance(vk::InstanceOptions{});
    std::vector<DeviceInfo> result;
    for (const auto& d : vk::list_physical_devices(instance)) result.push_back(to_info(d));
    return result;
  });
}

TuneResult tune_kernels(Context& context, int width, int height) {
  return host_memory_guard([&] {
    net::TuningOptions options;
    options.width = width;
    options.height = height;
    const net::TuningReport report = net::tune_conv_kernels(*context.gpu_, options);
    TuneResult result;
    result.cache_path = report.cache_path;
    result.seconds = report.seconds;
    for (const net::ProblemTiming& problem : report.problems)
      for (const net::CandidateTiming& c : problem.candidates)
        result.timings.push_back({ops::problem_name(problem.problem), ops::kernel_name(c.kernel), c.first_seconds,
                                  c.steady_ms, c.agrees, c.kernel == problem.winner});
    return result;
  });
}

const DeviceInfo& Context::device() const { return info_; }
bool Context::validation_enabled() const { return gpu_->validation_enabled(); }
size_t Context::validation_message_count() const { return gpu_->validation_message_count(); }

struct Weights::Data {
  WeightsFile file;
  // The device copy per context, shared by every estimator on that context.
  std::mutex mutex;
  std::map<GpuContext*, std::weak_ptr<net::DeviceWeights>> on_device;

  std::shared_ptr<net::DeviceWeights> device_copy(GpuContext& gpu) {
    std::lock_guard<std::mutex> lock(mutex);
    auto& slot = on_device[&gpu];
    auto copy = slot.lock();
    if (!copy) {
      copy = std::make_shared<net::DeviceWeights>(gpu, file);
      slot = copy;
    }
    return copy;
  }
};

Weights::Weights(std::unique_ptr<Data> data) : data_(std::move(data)) {}
Weights::~Weights() = default;

std::shared_ptr<const Weights> Weights::load(const std::string& path) {
  return host_memory_guard([&] {
    auto data = std::make_unique<Data>();
    const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxCheckpointBytes, "a weights file or checkpoint");
    if (looks_like_torch_checkpoint(bytes)) {
      // Converted in memory through the very bytes `vkdps convert` would
      // write, so both routes give the same weights.
      const std::vector<WeightTensor> tensors = net::convert_dpsnet_checkpoint(bytes, false, path);
      data->file = WeightsFile::parse(WeightsFile::serialize(WeightsHeader{}, tensors, false), path);
    } else {
      data->file = WeightsFile::parse(bytes, path);
    }
    net::validate_dpsnet_weights(data->file, path);

    return std::shared_ptr<const Weights>(new Weights(std::move(data)));
  });
}

// An estimator: its context, the weights it keeps alive (DPSNet), and its method.
struct DepthEstimator::Impl {
  std::shared_ptr<Context> context;
  std::shared_ptr<const Weights> weights;
  std::unique_ptr<api::DepthMethod> method;
  std::mutex mutex;  // one request at a time per estimator
};

DepthEstimator::DepthEstimator(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}

DepthEstimator::DepthEstimator(std::shared_ptr<Context> context, std::shared_ptr<const Weights> weights) try
    : impl_(std::make_shared<Impl>()) {
  if (!context || !weights) throw Error(ErrorCode::InvalidArgument, "DepthEstimator needs a context and weights");
  impl_->context = std::move(context);
  impl_->weights = std::move(weights);
  GpuContext& gpu = *impl_->context->gpu_;
  impl_->method = api::make_dpsnet_method(gpu, impl_->weights->data_->device_copy(gpu));
} catch (const std::bad_alloc&) {
  throw_host_memory_exhausted();
}

namespace {

// A weights-free estimator (classic, PatchMatch): the context, and the method that `make` builds on it.
template <typename Impl, typename Make>
std::shared_ptr<Impl> weights_free_impl(std::shared_ptr<Context> context, const char* factory, Make make) {
  if (!context) throw Error(ErrorCode::InvalidArgument, std::string(factory) + " needs a context");
  return host_memory_guard([&] {
    auto impl = std::make_shared<Impl>();
    impl->context = std::move(context);
    impl->method = make(*impl->context);
    return impl;
  });
}

}  // namespace

DepthEstimator DepthEstimator::classic(std::shared_ptr<Context> context) {
  return DepthEstimator(weights_free_impl<Impl>(std::move(context), "DepthEstimator::classic",
                                                [](Context& c) { return api::make_classic_method(*c.gpu_); }));
}

DepthEstimator DepthEstimator::patchmatch(std::shared_ptr<Context> context) {
  return DepthEstimator(weights_free_impl<Impl>(std::move(context), "DepthEstimator::patchmatch",
                                                [](Context& c) { return api::make_patchmatch_method(*c.gpu_); }));
}

DepthEstimator::~DepthEstimator() = default;
DepthEstimator::DepthEstimator(DepthEstimator&&) noexcept = default;
DepthEstimator& DepthEstimator::operator=(DepthEstimator&&) noexcept = default;

namespace {

// The arguments of check_fits() and warm_up(), checked for the one named `what`.
void check_request_size(const char* what, int width, int height, int labels, int source_views) {
  if (width <= 0 || height <= 0 || labels < 2 || source_views < 1)
    throw Error(ErrorCode::InvalidArgument, std::string(what) +
                                                ": expected a positive size, 2 or more labels and a "
                                                "source view, got " +
                                                std::to_string(width) + "x" + std::to_string(height) + ", " +
                                                std::to_string(labels) + " labels, " + std::to_string(source_views) +
                                                " source views");
}

}  // namespace

void DepthEstimator::check_fits(int width, int height, int labels, int source_views) const {
  check_request_size("check_fits", width, height, labels, source_views);
  host_memory_guard([&] { impl_->method->check_fits(width, height, labels, source_views); });
}

void DepthEstimator::warm_up(int width, int height, int labels, int source_views) {
  check_request_size("warm_up", width, height, labels, source_views);
  host_memory_guard([&] {
    impl_->method->check_fits(width, height, labels, source_views);
    // Grey views from cameras a sideways step apart: every request of a size binds the same
    // pipelines, whatever its pixels and poses.
    const std::vector<uint8_t> grey(static_cast<size_t>(width) * height * 3, 128);
    const double f = std::max(width, height);
    DepthRequest request;
    request.reference = {.image = {.width = width, .height = height, .pixels = grey.data()},
                         .camera = {.K = {f, 0, width / 2.0, 0, f, height / 2.0, 0, 0, 1},
                                    .world_to_camera = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}}};
    request.labels = labels;
    for (int s = 0; s < source_views; ++s) {
      View source = request.reference;
      source.camera.world_to_camera[3] = -0.1 * (s + 1);
      request.sources.push_back(source);
    }
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->method->run(request, {});
  });
}

DepthEstimator DepthEstimator::create(std::shared_ptr<Context> context, Method method,
                                      std::shared_ptr<const Weights> weights) {
  if (method == Method::Dpsnet) return DepthEstimator(std::move(context), std::move(weights));
  if (weights)
    throw Error(ErrorCode::InvalidArgument, std::string("the ") + method_name(method) + " method takes no weights");
  return method == Method::Classic ? classic(std::move(context)) : patchmatch(std::move(context));
}

Method DepthEstimator::kind() const { return impl_->method->kind(); }

const char* DepthEstimator::method() const { return method_name(kind()); }

DepthResult DepthEstimator::run(const DepthRequest& request, const ProgressCallback& progress) {
  return host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    return impl_->method->run(request, progress);
  });
}

Submission DepthEstimator::submit(const DepthRequest& request) {
  return host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->method->submit(request);
    return Submission(impl_);
  });
}

namespace {

constexpr const char* kEstimatorDestroyed = "the estimator of this submission was destroyed";

}  // namespace

bool Submission::ready() const {
  const auto impl = estimator_.lock();
  if (!impl) throw Error(ErrorCode::InvalidArgument, kEstimatorDestroyed);
  std::lock_guard<std::mutex> lock(impl->mutex);
  return impl->method->finished();
}

DepthResult Submission::wait() {
  return host_memory_guard([&] {
    const auto impl = estimator_.lock();
    if (!impl) throw Error(ErrorCode::InvalidArgument, kEstimatorDestroyed);
    std::lock_guard<std::mutex> lock(impl->mutex);
    return impl->method->wait_submitted();
  });
}

void DepthEstimator::record(VkCommandBuffer command_buffer, const DepthRequest& request) {
  host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->method->record(command_buffer, request);
  });
}

DepthResult DepthEstimator::collect() {
  return host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    return impl_->method->collect();
  });
}

}  // namespace vkdps
