#include "api/depth_method.hpp"

#include <cmath>
#include <string>

#include "runtime/gpu_context.hpp"

namespace vkdps::api {
namespace {

[[noreturn]] void refuse_device_path(const char* call) {
  throw Error(ErrorCode::InvalidArgument, std::string(call) + " is available for DPSNet only");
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

bool has_device_images(const DepthRequest& r) {
  if (r.reference.image.vk_image || r.reference.image.vk_buffer) return true;
  for (const auto& s : r.sources)
    if (s.image.vk_image || s.image.vk_buffer) return true;
  return false;
}

}  // namespace

void DepthMethod::submit(const DepthRequest&) { refuse_device_path("submit()"); }
void DepthMethod::record(VkCommandBuffer, const DepthRequest&) { refuse_device_path("record()"); }
DepthResult DepthMethod::collect() { refuse_device_path("collect()"); }
bool DepthMethod::finished() const { refuse_device_path("submit()"); }
DepthResult DepthMethod::wait_submitted() { refuse_device_path("submit()"); }

net::DpsnetInput to_input(const DepthRequest& r) {
  net::DpsnetInput in;
  in.reference = to_view(r.reference);
  for (const auto& s : r.sources) in.sources.push_back(to_view(s));
  in.labels = r.labels;
  in.min_depth = r.min_depth;
  return in;
}

void check_no_view_maps(const DepthRequest& r) {
  bool any = r.reference.depth || r.reference.normals;
  for (const auto& s : r.sources) any = any || s.depth || s.normals;
  if (any) throw Error(ErrorCode::InvalidArgument, "views' depth and normal maps are inputs of patchmatch only");
}

void check_host_request(const DepthRequest& request, Method method) {
  if (request.initial_depth)
    throw Error(ErrorCode::InvalidArgument, "the initial (pre-aggregation) depth exists only for DPSNet");
  if (has_device_images(request) || request.depth_buffer || request.depth_image)
    throw Error(ErrorCode::InvalidArgument,
                std::string("the ") + method_name(method) + " method reads and writes host memory only");
}

RequestClock::RequestClock(GpuContext& gpu)
    : gpu_(gpu),
      start_(std::chrono::steady_clock::now()),
      pipeline_seconds_start_(gpu.pipelines().creation_seconds()) {}

void RequestClock::stamp(DepthResult& result) const {
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  result.pipeline_seconds = gpu_.pipelines().creation_seconds() - pipeline_seconds_start_;
}

float mask_limit(const DepthRequest& request) {
  return request.raw_depth ? 0.0f : static_cast<float>(request.labels) * request.min_depth;
}

void mask_result(DepthResult& result, float far_limit) {
  if (far_limit == 0) return;
  mask_invalid_depth(result.depth, &result.confidence, far_limit,
                     result.normals.values.empty() ? nullptr : &result.normals);
  if (!result.initial_depth.values.empty()) mask_invalid_depth(result.initial_depth, nullptr, far_limit);
}

}  // namespace vkdps::api

namespace vkdps {

void mask_invalid_depth(DepthMap& depth, DepthMap* confidence, float far_limit, DepthMap* normals) {
  const size_t plane = depth.values.size();
  if (normals && normals->values.size() != 3 * plane)
    throw Error(ErrorCode::InvalidArgument, "normals: " + std::to_string(normals->values.size()) +
                                                " values for a depth map of " + std::to_string(plane) + " pixels");
  for (size_t i = 0; i < plane; ++i) {
    float& d = depth.values[i];
    if (!std::isfinite(d) || d <= 0 || d > far_limit) d = 0;
    if (d != 0) continue;
    if (confidence) confidence->values[i] = 0;
    if (normals) normals->values[i] = normals->values[plane + i] = normals->values[2 * plane + i] = 0;
  }
}

}  // namespace vkdps
