// The one interface behind DepthEstimator: each depth method (DPSNet, classic,
// PatchMatch) implements it, so the estimator never asks which method it holds.
#pragma once

#include <chrono>
#include <memory>

#include "net/dpsnet_input.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps {

namespace net {
class DeviceWeights;
}

namespace api {

class DepthMethod {
 public:
  virtual ~DepthMethod() = default;
  virtual Method kind() const = 0;
  // Throws Error(LimitExceeded) when a request of this size could not run on the device,
  // and Error(InvalidArgument) for an image below every method's least side: whatever
  // run() refuses for its size, labels or source count alone.
  virtual void check_fits(int width, int height, int labels, int source_views) const = 0;
  // Runs `request` to its result.
  virtual DepthResult run(const DepthRequest& request, const ProgressCallback& progress) = 0;

  // The device path: DepthEstimator::submit, record and collect, and Submission's
  // finished and wait. Only DPSNet records its whole forward into one command
  // buffer; the others run host steps between their passes, so by default each
  // of these refuses, naming the call.
  virtual void submit(const DepthRequest& request);
  virtual void record(VkCommandBuffer command_buffer, const DepthRequest& request);
  virtual DepthResult collect();
  virtual bool finished() const;
  virtual DepthResult wait_submitted();
};

std::unique_ptr<DepthMethod> make_dpsnet_method(GpuContext& gpu, std::shared_ptr<net::DeviceWeights> weights);
std::unique_ptr<DepthMethod> make_classic_method(GpuContext& gpu);
std::unique_ptr<DepthMethod> make_patchmatch_method(GpuContext& gpu);

// The request in the network's terms: host pixels or device images, intrinsics, poses.
net::DpsnetInput to_input(const DepthRequest& request);
// Views' depth and normal maps are PatchMatch's inputs; the other methods refuse them.
void check_no_view_maps(const DepthRequest& request);
// The weights-free methods read host pixels and return host maps only.
void check_host_request(const DepthRequest& request, Method method);

// The far limit a request's result is masked with (mask_invalid_depth): labels *
// min_depth, or 0 when it asks for raw depth; mask_result with 0 leaves the maps as they are.
float mask_limit(const DepthRequest& request);
void mask_result(DepthResult& result, float far_limit);

// A request's wall-clock seconds and the pipeline creation seconds it caused,
// from construction to stamp().
class RequestClock {
 public:
  explicit RequestClock(GpuContext& gpu);
  void stamp(DepthResult& result) const;

 private:
  GpuContext& gpu_;
  std::chrono::steady_clock::time_point start_;
  double pipeline_seconds_start_;
};

}  // namespace api
}  // namespace vkdps
