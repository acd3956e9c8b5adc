// DPSNet behind DepthEstimator: its whole forward is recorded into one command
// buffer, ours (run, submit) or the application's (record), and collected once
// the device has run it.
#include <optional>

#include "api/depth_method.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "runtime/gpu_context.hpp"
#include "vk/command_recorder.hpp"

namespace vkdps::api {
namespace {

net::DepthTarget to_target(const DepthRequest& r) {
  return {r.depth_buffer, r.depth_buffer_offset, r.depth_image, r.depth_image_layout};
}

class DpsnetMethod final : public DepthMethod {
 public:
  DpsnetMethod(GpuContext& gpu, std::shared_ptr<net::DeviceWeights> weights)
      : gpu_(gpu), weights_(std::move(weights)), dpsnet_(gpu, *weights_) {}

  Method kind() const override { return Method::Dpsnet; }
  void check_fits(int width, int height, int labels, int source_views) const override {
    net::check_image_side(width, height, "DPSNet", "the reference view");
    dpsnet_.check_fits(height, width, labels, source_views, false);
  }
  DepthResult run(const DepthRequest& request, const ProgressCallback& progress) override;
  void submit(const DepthRequest& request) override;
  void record(VkCommandBuffer command_buffer, const DepthRequest& request) override;
  DepthResult collect() override;
  bool finished() const override { return recorder_->finished(); }
  DepthResult wait_submitted() override;

 private:
  // The request between record_forward() and finish().
  struct InFlight {
    int width = 0, height = 0;
    bool initial_depth = false;
    float mask_limit = 0;
    RequestClock clock;
  };

  // Records the forward of `request` between `open(recorder)` and `close(recorder)`
  // (begin and submit, or the application's command buffer), in flight from then
  // until finish().
  template <typename Open, typename Close>
  void record_forward(const DepthRequest& request, const net::DpsnetOptions& options, Open&& open, Close&& close);
  DepthResult finish();

  GpuContext& gpu_;
  std::shared_ptr<net::DeviceWeights> weights_;  // shared per context
  net::DpsnetVulkan dpsnet_;
  std::unique_ptr<vk::CommandRecorder> recorder_;  // run() and submit()
  std::optional<InFlight> in_flight_;
};

net::DpsnetOptions options_of(const DepthRequest& request) {
  net::DpsnetOptions options;
  options.initial_depth = request.initial_depth;
  // Masked on the device too, for the copies into the application's buffer and image.
  options.far_limit = mask_limit(request);
  return options;
}

template <typename Open, typename Close>
void DpsnetMethod::record_forward(const DepthRequest& request, const net::DpsnetOptions& options, Open&& open,
                                  Close&& close) {
  const net::DpsnetInput input = to_input(request);
  check_no_view_maps(request);
  if (!recorder_) recorder_ = std::make_unique<vk::CommandRecorder>(gpu_.device());
  if (in_flight_)
    throw Error(ErrorCode::InvalidArgument, "the previous forward of this estimator is not collected yet");
  in_flight_.emplace(InFlight{request.reference.image.width, request.reference.image.height, request.initial_depth,
                              mask_limit(request), RequestClock(gpu_)});
  try {
    open(*recorder_);
    const net::DepthTarget target = to_target(request);
    dpsnet_.record(input, options, *recorder_, &target);
  } catch (...) {
    in_flight_.reset();
    throw;
  }
  try {
    close(*recorder_);
  } catch (...) {
    in_flight_.reset();
    dpsnet_.discard();
    throw;
  }
}

DepthResult DpsnetMethod::finish() {
  const InFlight request = *in_flight_;
  in_flight_.reset();
  auto out = dpsnet_.collect();
  const int w = request.width, h = request.height;
  DepthResult result;
  result.depth = {w, h, std::move(out.depth)};
  result.confidence = {w, h, std::move(out.confidence)};
  if (request.initial_depth) result.initial_depth = {w, h, std::move(out.initial_depth)};
  result.peak_device_bytes = out.peak_device_bytes;
  result.features_reused = out.features_reused;
  for (const auto& stage : out.stage_seconds) result.stage_seconds.emplace_back(stage.stage, stage.seconds);
  mask_result(result, request.mask_limit);
  request.clock.stamp(result);
  return result;
}

DepthResult DpsnetMethod::run(const DepthRequest& request, const ProgressCallback& progress) {
  net::DpsnetOptions options = options_of(request);
  options.progress = progress;
  options.stage_timings = static_cast<bool>(progress) && gpu_.device().timestamps_supported();
  record_forward(
      request, options, [](vk::CommandRecorder& r) { r.begin(); },
      [this](vk::CommandRecorder& r) {
        r.submit();
        dpsnet_.wait(r);
      });
  return finish();
}

void DpsnetMethod::submit(const DepthRequest& request) {
  record_forward(
      request, options_of(request), [](vk::CommandRecorder& r) { r.begin(); },
      [](vk::CommandRecorder& r) { r.submit(); });
}

void DpsnetMethod::record(VkCommandBuffer command_buffer, const DepthRequest& request) {
  if (command_buffer == VK_NULL_HANDLE) throw Error(ErrorCode::InvalidArgument, "record() needs a command buffer");
  record_forward(
      request, options_of(request), [command_buffer](vk::CommandRecorder& r) { r.begin_external(command_buffer); },
      [](vk::CommandRecorder& r) { r.end_external(); });
}

DepthResult DpsnetMethod::collect() {
  if (!in_flight_) throw Error(ErrorCode::InvalidArgument, "collect() without a recorded forward");
  return finish();
}

DepthResult DpsnetMethod::wait_submitted() {
  if (!in_flight_) throw Error(ErrorCode::InvalidArgument, "this submission was already waited for");
  try {
    recorder_->wait();
  } catch (...) {
    in_flight_.reset();
    dpsnet_.discard();
    throw;
  }
  return finish();
}

}  // namespace

std::unique_ptr<DepthMethod> make_dpsnet_method(GpuContext& gpu, std::shared_ptr<net::DeviceWeights> weights) {
  return std::make_unique<DpsnetMethod>(gpu, std::move(weights));
}

}  // namespace vkdps::api
