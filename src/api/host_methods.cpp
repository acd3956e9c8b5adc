// The weights-free methods behind DepthEstimator: the classic plane sweep and
// PatchMatch, which read host pixels and run their passes to the result.
#include <string>

#include "api/depth_method.hpp"
#include "net/classic_stereo.hpp"
#include "net/patchmatch_stereo.hpp"

namespace vkdps::api {
namespace {

// A host method's maps as the request's result: the reference's size, masked, timed.
DepthResult host_result(const DepthRequest& request, const RequestClock& clock, std::vector<float>&& depth,
                        std::vector<float>&& confidence, std::vector<float>&& normals, uint64_t peak_device_bytes) {
  const int w = request.reference.image.width, h = request.reference.image.height;
  DepthResult result;
  result.depth = {w, h, std::move(depth)};
  result.confidence = {w, h, std::move(confidence)};
  if (!normals.empty()) result.normals = {w, h, std::move(normals)};
  result.peak_device_bytes = peak_device_bytes;
  mask_result(result, mask_limit(request));
  clock.stamp(result);
  return result;
}

class ClassicMethod final : public DepthMethod {
 public:
  explicit ClassicMethod(GpuContext& gpu) : gpu_(gpu), classic_(gpu) {}

  Method kind() const override { return Method::Classic; }
  void check_fits(int width, int height, int labels, int source_views) const override {
    net::check_image_side(width, height, "the classic method", "the reference view");
    classic_.check_fits(height, width, labels, source_views);
  }
  DepthResult run(const DepthRequest& request, const ProgressCallback& progress) override {
    check_host_request(request, kind());
    const RequestClock clock(gpu_);
    check_no_view_maps(request);
    auto out = classic_.run(to_input(request), progress);
    return host_result(request, clock, std::move(out.depth), std::move(out.confidence), {}, out.peak_device_bytes);
  }

 private:
  GpuContext& gpu_;
  net::ClassicStereo classic_;
};

// PatchMatch's inputs: the views, and each view's depth and normal maps where given.
net::PatchMatchInput patchmatch_input(const DepthRequest& request) {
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
  return input;
}

class PatchMatchMethod final : public DepthMethod {
 public:
  explicit PatchMatchMethod(GpuContext& gpu) : gpu_(gpu), patchmatch_(gpu) {}

  Method kind() const override { return Method::PatchMatch; }
  void check_fits(int width, int height, int, int source_views) const override {
    net::check_image_side(width, height, "PatchMatch", "the reference view");
    patchmatch_.check_fits(height, width, source_views);
  }
  DepthResult run(const DepthRequest& request, const ProgressCallback& progress) override {
    check_host_request(request, kind());
    const RequestClock clock(gpu_);
    auto out = patchmatch_.run(patchmatch_input(request), progress);
    DepthResult result = host_result(request, clock, std::move(out.depth), std::move(out.confidence),
                                     std::move(out.normals), out.peak_device_bytes);
    result.features_reused = out.sources_reused;
    return result;
  }

 private:
  GpuContext& gpu_;
  net::PatchMatchStereo patchmatch_;
};

}  // namespace

std::unique_ptr<DepthMethod> make_classic_method(GpuContext& gpu) { return std::make_unique<ClassicMethod>(gpu); }
std::unique_ptr<DepthMethod> make_patchmatch_method(GpuContext& gpu) { return std::make_unique<PatchMatchMethod>(gpu); }

}  // namespace vkdps::api
