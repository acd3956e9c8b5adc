// The public API over the internal runtime: Context wraps GpuContext,
// Weights holds a validated WeightsFile, DepthEstimator runs DPSNet or the
// classical plane sweep.
#include "vkdps/vkdps.hpp"

#include <chrono>
#include <cstdlib>
#include <mutex>

#include "net/classic_stereo.hpp"
#include "net/device_weights.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "runtime/gpu_context.hpp"
#include "weights/weights_file.hpp"

namespace vkdps {
namespace {

DeviceInfo to_info(const vk::PhysicalDeviceInfo& d) {
  return {d.index, d.name, d.type, d.driver, d.device_local_bytes};
}

net::ViewInput to_view(const View& v) {
  net::ViewInput in;
  in.width = v.image.width;
  in.height = v.image.height;
  in.rgb = v.image.pixels;
  in.K = v.camera.K;
  in.pose = v.camera.world_to_camera;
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

}  // namespace

Context::Context(const ContextOptions& options) {
  GpuContextOptions gpu_options;
  gpu_options.device = options.device;
  // VKDPS_VALIDATION=1 turns the layer on for programs that do not expose the option (the tests set it).
  const char* env = std::getenv("VKDPS_VALIDATION");
  gpu_options.validation = options.validation || (env != nullptr && std::string(env) == "1");
  gpu_ = std::make_unique<GpuContext>(gpu_options);
  info_ = to_info(gpu_->device().info());
}

Context::~Context() = default;

std::vector<DeviceInfo> Context::list_devices() {
  vk::Instance instance(vk::InstanceOptions{});
  std::vector<DeviceInfo> result;
  for (const auto& d : vk::list_physical_devices(instance)) result.push_back(to_info(d));
  return result;
}

const DeviceInfo& Context::device() const { return info_; }
size_t Context::validation_message_count() const { return gpu_->validation_message_count(); }
GpuContext& Context::gpu() { return *gpu_; }

struct Weights::Data {
  WeightsFile file;
};

Weights::Weights(std::unique_ptr<Data> data) : data_(std::move(data)) {}
Weights::~Weights() = default;

std::shared_ptr<const Weights> Weights::load(const std::string& path) {
  auto data = std::make_unique<Data>(Data{WeightsFile::load(path)});
  validate_dpsnet_weights(data->file, path);
  return std::shared_ptr<const Weights>(new Weights(std::move(data)));
}

struct DepthEstimator::Impl {
  std::shared_ptr<Context> context;
  std::shared_ptr<const Weights> weights;
  std::unique_ptr<net::DeviceWeights> device_weights;  // DPSNet only
  std::unique_ptr<net::DpsnetVulkan> dpsnet;
  std::unique_ptr<net::ClassicStereo> classic;
  std::mutex mutex;  // one request at a time per estimator
};

DepthEstimator::DepthEstimator(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

DepthEstimator::DepthEstimator(std::shared_ptr<Context> context, std::shared_ptr<const Weights> weights)
    : impl_(std::make_unique<Impl>()) {
  if (!context || !weights) throw Error(ErrorCode::InvalidArgument, "DepthEstimator needs a context and weights");
  impl_->context = std::move(context);
  impl_->weights = std::move(weights);
  impl_->device_weights = std::make_unique<net::DeviceWeights>(impl_->context->gpu(), impl_->weights->data().file);
  impl_->dpsnet = std::make_unique<net::DpsnetVulkan>(impl_->context->gpu(), *impl_->device_weights);
}

DepthEstimator DepthEstimator::classic(std::shared_ptr<Context> context) {
  if (!context) throw Error(ErrorCode::InvalidArgument, "DepthEstimator::classic needs a context");
  auto impl = std::make_unique<Impl>();
  impl->context = std::move(context);
  impl->classic = std::make_unique<net::ClassicStereo>(impl->context->gpu());
  return DepthEstimator(std::move(impl));
}

DepthEstimator::~DepthEstimator() = default;
DepthEstimator::DepthEstimator(DepthEstimator&&) noexcept = default;
DepthEstimator& DepthEstimator::operator=(DepthEstimator&&) noexcept = default;

const char* DepthEstimator::method() const { return impl_->dpsnet ? "dpsnet" : "classic"; }

DepthResult DepthEstimator::run(const DepthRequest& request, const ProgressCallback& progress) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  const auto start = std::chrono::steady_clock::now();
  const net::DpsnetInput input = to_input(request);
  DepthResult result;
  const int w = request.reference.image.width, h = request.reference.image.height;
  if (impl_->dpsnet) {
    net::DpsnetOptions options;
    options.initial_depth = request.initial_depth;
    options.progress = progress;
    auto out = impl_->dpsnet->run(input, options);
    result.depth = {w, h, std::move(out.depth)};
    if (request.initial_depth) result.initial_depth = {w, h, std::move(out.initial_depth)};
    result.peak_device_bytes = out.peak_device_bytes;
  } else {
    if (request.initial_depth)
      throw Error(ErrorCode::InvalidArgument, "the initial (pre-aggregation) depth exists only for DPSNet");
    auto out = impl_->classic->run(input, progress);
    result.depth = {w, h, std::move(out.depth)};
    result.peak_device_bytes = out.peak_device_bytes;
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace vkdps
