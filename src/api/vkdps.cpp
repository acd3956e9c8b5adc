// The public API over the internal runtime: Context wraps GpuContext,
// Weights holds a validated WeightsFile, DepthEstimator runs DPSNet or the
// classical plane sweep.
#include "vkdps/vkdps.hpp"

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <map>
#include <mutex>

#include "util/bounded_file.hpp"
#include "net/classic_stereo.hpp"
#include "net/conv_tuning.hpp"
#include "net/patchmatch_stereo.hpp"
#include "net/device_weights.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "net/dpsnet_weights.hpp"
#include "runtime/gpu_context.hpp"
#include "vk/command_recorder.hpp"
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

net::ViewInput to_view(const View& v) {
  net::ViewInput in;
  in.width = v.image.width;
  in.height = v.image.height;
  in.rgb = v.image.pixels;
  in.rgb_f32 = v.image.pixels_f32;
  in.image = v.image.vk_image;
  in.image_layout = v.image.vk_image_layout;
  in.buffer = v.image.vk_buffer;
  in.buffer_offset = v.image.vk_buffer_offset;
  in.K = v.camera.K;
  in.pose = v.camera.world_to_camera;
  in.feature_key = v.image.feature_id;
  return in;
}

net::DpsnetInput to_input(const DepthRequest& r) {
  net::DpsnetInput in;
  in.reference = to_view(r.reference);
  for (const auto& s : r.sources) in.sources.push_back(to_view(s));
  in.labels = r.labels;
  in.min_depth = r.min_depth;
  return in;
}

net::DepthTarget to_target(const DepthRequest& r) {
  return {r.depth_buffer, r.depth_buffer_offset, r.depth_image, r.depth_image_layout};
}

// Views' depth and normal maps are PatchMatch's inputs; the other methods refuse them.
void check_no_view_maps(const DepthRequest& r) {
  bool any = r.reference.depth || r.reference.normals;
  for (const auto& s : r.sources) any = any || s.depth || s.normals;
  if (any) throw Error(ErrorCode::InvalidArgument, "views' depth and normal maps are inputs of patchmatch only");
}

bool has_device_images(const DepthRequest& r) {
  if (r.reference.image.vk_image || r.reference.image.vk_buffer) return true;
  for (const auto& s : r.sources)
    if (s.image.vk_image || s.image.vk_buffer) return true;
  return false;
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

struct DepthEstimator::Impl {
  std::shared_ptr<Context> context;
  std::shared_ptr<const Weights> weights;
  std::shared_ptr<net::DeviceWeights> device_weights;  // DPSNet only, shared per context
  std::unique_ptr<net::DpsnetVulkan> dpsnet;
  std::unique_ptr<net::ClassicStereo> classic;
  std::unique_ptr<net::PatchMatchStereo> patchmatch;
  std::mutex mutex;                               // one request at a time per estimator
  std::unique_ptr<vk::CommandRecorder> recorder;  // submit()
  // The request being executed by submit() or record(), for collect().
  int width = 0, height = 0;
  bool initial_depth = false, in_flight = false;
  std::chrono::steady_clock::time_point start;
  double pipeline_seconds_before = 0;  // the context's pipeline creation seconds at begin()

  double pipeline_seconds() const { return context->gpu_->pipelines().creation_seconds(); }

  // Throws LimitExceeded when a request of this size could not run (DepthEstimator::check_fits).
  void check_fits(int width, int height, int labels, int source_views) const {
    if (dpsnet) {
      dpsnet->check_fits(height, width, labels, source_views, false);
    } else if (patchmatch) {
      patchmatch->check_fits(height, width, source_views);
    } else {
      classic->check_fits(height, width);
    }
  }
  void check_dpsnet(const char* what) const {
    if (!dpsnet) throw Error(ErrorCode::InvalidArgument, std::string(what) + " is available for DPSNet only");
  }
  void begin(const DepthRequest& request) {
    if (in_flight)
      throw Error(ErrorCode::InvalidArgument, "the previous forward of this estimator is not collected yet");
    width = request.reference.image.width;
    height = request.reference.image.height;
    initial_depth = request.initial_depth;
    start = std::chrono::steady_clock::now();
    pipeline_seconds_before = pipeline_seconds();
    in_flight = true;
  }
  DepthResult run(const DepthRequest& request, const ProgressCallback& progress);
  // Records the DPSNet forward of `request` into the recorder between
  // `open(recorder)` and `close(recorder)` (begin and submit, or the
  // application's command buffer), in flight from then until finish().
  template <typename Open, typename Close>
  void record_forward(const DepthRequest& request, const net::DpsnetOptions& options, Open&& open, Close&& close) {
    const net::DpsnetInput input = to_input(request);
    check_no_view_maps(request);
    if (!recorder) recorder = std::make_unique<vk::CommandRecorder>(context->gpu_->device());
    begin(request);
    try {
      open(*recorder);
      const net::DepthTarget target = to_target(request);
      dpsnet->record(input, options, *recorder, &target);
    } catch (...) {
      in_flight = false;
      throw;
    }
    try {
      close(*recorder);
    } catch (...) {
      in_flight = false;
      dpsnet->discard();
      throw;
    }
  }
  DepthResult finish() {
    in_flight = false;
    auto out = dpsnet->collect();
    DepthResult result;
    result.depth = {width, height, std::move(out.depth)};
    result.confidence = {width, height, std::move(out.confidence)};
    if (initial_depth) result.initial_depth = {width, height, std::move(out.initial_depth)};
    result.peak_device_bytes = out.peak_device_bytes;
    result.features_reused = out.features_reused;
    for (const auto& stage : out.stage_seconds) result.stage_seconds.emplace_back(stage.stage, stage.seconds);
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    result.pipeline_seconds = pipeline_seconds() - pipeline_seconds_before;
    return result;
  }
};

DepthEstimator::DepthEstimator(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}

DepthEstimator::DepthEstimator(std::shared_ptr<Context> context, std::shared_ptr<const Weights> weights) try
    : impl_(std::make_shared<Impl>()) {
  if (!context || !weights) throw Error(ErrorCode::InvalidArgument, "DepthEstimator needs a context and weights");
  impl_->context = std::move(context);
  impl_->weights = std::move(weights);
  GpuContext& gpu = *impl_->context->gpu_;
  impl_->device_weights = impl_->weights->data_->device_copy(gpu);
  impl_->dpsnet = std::make_unique<net::DpsnetVulkan>(gpu, *impl_->device_weights);
} catch (const std::bad_alloc&) {
  throw_host_memory_exhausted();
}

namespace {

// A weights-free estimator's state (classic, PatchMatch): the context, and the method that
// `make` builds in it.
template <typename Impl, typename Make>
std::shared_ptr<Impl> weights_free_impl(std::shared_ptr<Context> context, const char* factory, Make make) {
  if (!context) throw Error(ErrorCode::InvalidArgument, std::string(factory) + " needs a context");
  return host_memory_guard([&] {
    auto impl = std::make_shared<Impl>();
    impl->context = std::move(context);
    make(*impl);
    return impl;
  });
}

}  // namespace

DepthEstimator DepthEstimator::classic(std::shared_ptr<Context> context) {
  return DepthEstimator(weights_free_impl<Impl>(std::move(context), "DepthEstimator::classic", [](Impl& impl) {
    impl.classic = std::make_unique<net::ClassicStereo>(*impl.context->gpu_);
  }));
}

DepthEstimator DepthEstimator::patchmatch(std::shared_ptr<Context> context) {
  return DepthEstimator(weights_free_impl<Impl>(std::move(context), "DepthEstimator::patchmatch", [](Impl& impl) {
    impl.patchmatch = std::make_unique<net::PatchMatchStereo>(*impl.context->gpu_);
  }));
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
  host_memory_guard([&] { impl_->check_fits(width, height, labels, source_views); });
}

void DepthEstimator::warm_up(int width, int height, int labels, int source_views) {
  check_request_size("warm_up", width, height, labels, source_views);
  host_memory_guard([&] {
    impl_->check_fits(width, height, labels, source_views);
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
    impl_->run(request, {});
  });
}

Method parse_method(const std::string& name) {
  if (name == "dpsnet") return Method::Dpsnet;
  if (name == "classic") return Method::Classic;
  if (name == "patchmatch") return Method::PatchMatch;
  throw Error(ErrorCode::InvalidArgument, "unknown method '" + name + "': dpsnet, classic or patchmatch");
}

const char* method_name(Method method) {
  switch (method) {
    case Method::Dpsnet:
      return "dpsnet";
    case Method::Classic:
      return "classic";
    case Method::PatchMatch:
      return "patchmatch";
  }
  throw Error(ErrorCode::InvalidArgument, "method_name: not a vkdps::Method");
}

DepthEstimator DepthEstimator::create(std::shared_ptr<Context> context, Method method,
                                      std::shared_ptr<const Weights> weights) {
  if (method == Method::Dpsnet) return DepthEstimator(std::move(context), std::move(weights));
  if (weights)
    throw Error(ErrorCode::InvalidArgument, std::string("the ") + method_name(method) + " method takes no weights");
  return method == Method::Classic ? classic(std::move(context)) : patchmatch(std::move(context));
}

Method DepthEstimator::kind() const {
  return impl_->dpsnet ? Method::Dpsnet : impl_->patchmatch ? Method::PatchMatch : Method::Classic;
}

const char* DepthEstimator::method() const { return method_name(kind()); }

DepthResult DepthEstimator::run(const DepthRequest& request, const ProgressCallback& progress) {
  return host_memory_guard([&] { return impl_->run(request, progress); });
}

DepthResult DepthEstimator::Impl::run(const DepthRequest& request, const ProgressCallback& progress) {
  std::lock_guard<std::mutex> lock(mutex);
  if (dpsnet) {
    net::DpsnetOptions options;
    options.initial_depth = request.initial_depth;
    options.progress = progress;
    options.stage_timings = static_cast<bool>(progress) && context->gpu_->device().timestamps_supported();
    record_forward(
        request, options, [](vk::CommandRecorder& r) { r.begin(); },
        [this](vk::CommandRecorder& r) {
          r.submit();
          dpsnet->wait(r);
        });
    return finish();
  }
  if (request.initial_depth)
    throw Error(ErrorCode::InvalidArgument, "the initial (pre-aggregation) depth exists only for DPSNet");
  if (has_device_images(request) || request.depth_buffer || request.depth_image)
    throw Error(ErrorCode::InvalidArgument, std::string("the ") + (patchmatch ? "patchmatch" : "classic") +
                                                " method reads and writes host memory only");
  const auto host_start = std::chrono::steady_clock::now();
  const double pipeline_seconds_start = pipeline_seconds();
  const int w = request.reference.image.width, h = request.reference.image.height;
  DepthResult result;
  if (patchmatch) {
    net::PatchMatchInput input;
    input.views = to_input(request);
    input.initial_depth = request.reference.depth;
    input.initial_normals = request.reference.normals;
    size_t with_depth = 0;
    for (const auto& s : request.sources) with_depth += s.depth != nullptr;
    if (with_depth != 0 && with_depth != request.sources.size())
      throw Error(ErrorCode::InvalidArgument, "patchmatch: give every source's depth map or none (" +
                                                  std::to_string(with_depth) + " of " +
                                                  std::to_string(request.sources.size()) + " given)");
    if (with_depth)
      for (const auto& s : request.sources) input.source_depth.push_back(s.depth);
    auto out = patchmatch->run(input, progress);
    result.depth = {w, h, std::move(out.depth)};
    result.confidence = {w, h, std::move(out.confidence)};
    result.normals = {w, h, std::move(out.normals)};
    result.peak_device_bytes = out.peak_device_bytes;
    result.features_reused = out.sources_reused;
  } else {
    check_no_view_maps(request);
    auto out = classic->run(to_input(request), progress);
    result.depth = {w, h, std::move(out.depth)};
    result.confidence = {w, h, std::move(out.confidence)};
    result.peak_device_bytes = out.peak_device_bytes;
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - host_start).count();
  result.pipeline_seconds = pipeline_seconds() - pipeline_seconds_start;
  return result;
}

Submission DepthEstimator::submit(const DepthRequest& request) {
  return host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->check_dpsnet("submit()");
    net::DpsnetOptions options;
    options.initial_depth = request.initial_depth;
    impl_->record_forward(
        request, options, [](vk::CommandRecorder& r) { r.begin(); }, [](vk::CommandRecorder& r) { r.submit(); });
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
  return impl->recorder->finished();
}

DepthResult Submission::wait() {
  return host_memory_guard([&] {
    const auto impl = estimator_.lock();
    if (!impl) throw Error(ErrorCode::InvalidArgument, kEstimatorDestroyed);
    std::lock_guard<std::mutex> lock(impl->mutex);
    if (!impl->in_flight) throw Error(ErrorCode::InvalidArgument, "this submission was already waited for");
    try {
      impl->recorder->wait();
    } catch (...) {
      impl->in_flight = false;
      impl->dpsnet->discard();
      throw;
    }
    return impl->finish();
  });
}

void DepthEstimator::record(VkCommandBuffer command_buffer, const DepthRequest& request) {
  host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->check_dpsnet("record()");
    if (command_buffer == VK_NULL_HANDLE) throw Error(ErrorCode::InvalidArgument, "record() needs a command buffer");
    net::DpsnetOptions options;
    options.initial_depth = request.initial_depth;
    impl_->record_forward(
        request, options, [command_buffer](vk::CommandRecorder& r) { r.begin_external(command_buffer); },
        [](vk::CommandRecorder& r) { r.end_external(); });
  });
}

DepthResult DepthEstimator::collect() {
  return host_memory_guard([&] {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->check_dpsnet("collect()");
    if (!impl_->in_flight) throw Error(ErrorCode::InvalidArgument, "collect() without a recorded forward");
    return impl_->finish();
  });
}

}  // namespace vkdps
