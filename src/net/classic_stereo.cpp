#include "net/classic_stereo.hpp"

#include <algorithm>
#include <chrono>
#include <opencv2/imgproc.hpp>

#include "ops/box_filter.hpp"
#include "ops/guided_filter.hpp"
#include "ops/zncc_cost.hpp"
#include "ops/copy_strided.hpp"
#include "ops/depth_regression.hpp"
#include "ops/plane_sweep_warp.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

// Grey levels in [0, 1] of an RGB8 image, resized to w x h (area averaging).
cv::Mat grey_image(const ViewInput& view, int w, int h) {
  // 8-bit pixels become float before the grey conversion, so that they give
  // the grey levels (and the depth) that the same values as float pixels give.
  cv::Mat rgb_f, grey, resized;
  if (view.rgb)
    cv::Mat(view.height, view.width, CV_8UC3, const_cast<uint8_t*>(view.rgb)).convertTo(rgb_f, CV_32FC3);
  else
    rgb_f = cv::Mat(view.height, view.width, CV_32FC3, const_cast<float*>(view.rgb_f32));
  cv::cvtColor(rgb_f, grey, cv::COLOR_RGB2GRAY);
  grey /= 255.0f;
  cv::resize(grey, resized, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  return resized;
}

// Box mean of radius r, normalised by the in-image window area, via a summed-area table.
cv::Mat box_mean(const cv::Mat& image, int r) {
  cv::Mat sum;
  cv::integral(image, sum, CV_64F);
  cv::Mat out(image.size(), CV_32F);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      int y0 = std::max(0, y - r), y1 = std::min(image.rows - 1, y + r) + 1;
      int x0 = std::max(0, x - r), x1 = std::min(image.cols - 1, x + r) + 1;
      double s = sum.at<double>(y1, x1) - sum.at<double>(y0, x1) - sum.at<double>(y1, x0) + sum.at<double>(y0, x0);
      out.at<float>(y, x) = static_cast<float>(s / ((y1 - y0) * (x1 - x0)));
    }
  return out;
}

std::vector<float> to_vector(const cv::Mat& m) {
  cv::Mat c = m.isContinuous() ? m : m.clone();
  return std::vector<float>(c.ptr<float>(), c.ptr<float>() + c.total());
}

}  // namespace

std::vector<float> classic_grey_levels(const ViewInput& view, int w, int h) {
  return to_vector(grey_image(view, w, h));
}

ClassicStereo::ClassicStereo(GpuContext& gpu, const ClassicOptions& options) : gpu_(gpu), options_(options) {
  if (options.downscale < 1 || options.zncc_radius < 1 || options.filter_radius < 1 || !(options.filter_eps > 0))
    throw Error(ErrorCode::InvalidArgument, "classic stereo: downscale, radii and eps must be positive");
}

size_t ClassicStereo::binding_limit() const {
  return std::min<size_t>(ops::max_binding_elements(gpu_.device()), 8u << 20);
}

void ClassicStereo::check_fits(int height, int width) const {
  const size_t plane = static_cast<size_t>(std::max(1, height / options_.downscale)) *
                       static_cast<size_t>(std::max(1, width / options_.downscale));
  // A chunk of labels at a time keeps each volume within one binding and ~32 MiB.
  if (plane > binding_limit()) {
    throw Error(ErrorCode::LimitExceeded, "classic stereo: a " + std::to_string(width) + "x" + std::to_string(height) +
                                              " image is too large for one binding of the device");
  }
}

ClassicOutputs ClassicStereo::run(const DpsnetInput& input,
                                  const std::function<void(const std::string&, double)>& progress) {
  validate_input(input);
  auto report = [&](const char* stage, double fraction) {
    if (progress) progress(stage, fraction);
  };
  const int H = input.reference.height, W = input.reference.width;
  const int h = std::max(1, H / options_.downscale), w = std::max(1, W / options_.downscale);
  const double sx = static_cast<double>(w) / W, sy = static_cast<double>(h) / H;
  const int L = input.labels, views = static_cast<int>(input.sources.size());
  const size_t plane = static_cast<size_t>(h) * w;
  gpu_.allocator().reset_peak();

  // Host preparation: grey images (+1 offset for the ZNCC validity test) and
  // the guide's statistics, which do not depend on the label.
  cv::Mat guide = grey_image(input.reference, w, h);
  cv::Mat mean_i = box_mean(guide, options_.filter_radius);
  cv::Mat mean_ii = box_mean(guide.mul(guide), options_.filter_radius);
  cv::Mat var_i = mean_ii - mean_i.mul(mean_i);
  std::vector<float> stats = to_vector(guide), mean_v = to_vector(mean_i), var_v = to_vector(var_i);
  stats.insert(stats.end(), mean_v.begin(), mean_v.end());
  stats.insert(stats.end(), var_v.begin(), var_v.end());
  std::vector<float> greys = to_vector(guide + 1.0f);
  for (const auto& s : input.sources) {
    auto g = to_vector(grey_image(s, w, h) + 1.0f);
    greys.insert(greys.end(), g.begin(), g.end());
  }

  check_fits(H, W);
  // The regression reads the whole filtered volume through one texel binding.
  const size_t texel_limit = ops::max_texel_binding_elements(gpu_.device());
  if (static_cast<size_t>(L) * plane > texel_limit)
    throw Error(ErrorCode::LimitExceeded, "classic stereo: " + std::to_string(L) + " labels of " + std::to_string(w) +
                                              "x" + std::to_string(h) + " floats exceed the device's " +
                                              std::to_string(texel_limit) +
                                              " per texel binding; use fewer labels or a larger downscale");
  const size_t limit = binding_limit();
  const int chunk = static_cast<int>(std::min<size_t>(L, limit / plane));
  const size_t volume = chunk * plane;
  auto buffer = [&](size_t count) { return gpu_.create_buffer(count * 4); };
  vk::Buffer grey_buf = buffer(greys.size()), stats_buf = buffer(stats.size());
  vk::Buffer warped = buffer(volume), cost = buffer(volume), mean_p = buffer(volume), mean_ip = buffer(volume),
             a = buffer(volume), b = buffer(volume), scratch = buffer(volume), filtered = buffer(L * plane),
             depth = buffer(static_cast<size_t>(H) * W), confidence = buffer(static_cast<size_t>(H) * W);
  gpu_.upload(grey_buf, greys.data(), greys.size() * 4);
  gpu_.upload(stats_buf, stats.data(), stats.size() * 4);
  auto span = [](const vk::Buffer& buf, size_t count) { return ops::DeviceSpan{buf.handle(), 0, count}; };
  const ops::DeviceSpan greys_span = span(grey_buf, greys.size()), stats_span = span(stats_buf, stats.size());
  const ops::DeviceSpan guide_span = stats_span.sub(0, plane);
  // The host's part before the one submission: a small share of the time
  // (0.03 of 3.0 s at 640 x 480 on lavapipe, AMD EPYC, 2026-12-20).
  report("prepare", 0.01);

  vk::CommandRecorder recorder(gpu_.device());
  ops::OpContext ctx{gpu_.device(), gpu_.pipelines(), recorder};
  recorder.begin();
  const auto K_ref = scale_intrinsics(input.reference.K, sx, sy);
  for (int l0 = 0; l0 < L; l0 += chunk) {
    const int n = std::min(chunk, L - l0);
    const size_t count = n * plane;
    for (int j = 0; j < views; ++j) {
      const auto rel = relative_pose(input.reference.pose, input.sources[j].pose);
      ops::PlaneSweepArgs sweep;
      sweep.reference = greys_span.sub(0, plane);
      sweep.source = greys_span.sub((j + 1) * plane, plane);
      sweep.output = span(warped, count);
      sweep.c_ref = 0;
      sweep.c_src = 1;
      sweep.h = h;
      sweep.w = w;
      sweep.labels = L;
      sweep.min_depth = input.min_depth;
      sweep.first_label = l0;
      sweep.label_count = n;
      sweep.geometry = ops::plane_sweep_geometry(K_ref, scale_intrinsics(input.sources[j].K, sx, sy), rel.R, rel.t);
      ops::record_plane_sweep(ctx, sweep);
      ops::ZnccCostArgs zncc{greys_span.sub(0, plane),
                             span(warped, count),
                             span(cost, count),
                             h,
                             w,
                             n,
                             options_.zncc_radius,
                             j > 0,
                             1.0f / views};
      ops::record_zncc_cost(ctx, zncc);
    }
    const int r = options_.filter_radius;
    ops::record_box_filter(ctx, span(cost, count), span(mean_p, count), span(scratch, count), n, h, w, r);
    ops::record_box_filter(ctx, span(cost, count), span(mean_ip, count), span(scratch, count), n, h, w, r, &guide_span);
    ops::record_guided_coefficients(ctx, span(mean_p, count), span(mean_ip, count), stats_span, span(a, count),
                                    span(b, count), n, h, w, options_.filter_eps);
    // mean(a) and mean(b) overwrite mean(p) and mean(Ip), which are dead by now.
    ops::record_box_filter(ctx, span(a, count), span(mean_p, count), span(scratch, count), n, h, w, r);
    ops::record_box_filter(ctx, span(b, count), span(mean_ip, count), span(scratch, count), n, h, w, r);
    ops::record_guided_output(ctx, span(mean_p, count), span(mean_ip, count), stats_span,
                              span(filtered, L * plane).sub(l0 * plane, count), n, h, w);
  }
  ops::DepthRegressionArgs regression{
      span(filtered, L * plane), span(depth, static_cast<size_t>(H) * W), L, h, w, H, W, input.min_depth,
      -options_.sharpness};
  regression.confidence = span(confidence, static_cast<size_t>(H) * W);
  regression.peak = true;
  ops::record_depth_regression(ctx, regression);
  recorder.submit_and_wait();
  report("sweep and filtering", 1.0);

  ClassicOutputs out;
  out.height = H;
  out.width = W;
  out.depth.resize(static_cast<size_t>(H) * W);
  gpu_.download(depth, out.depth.data(), out.depth.size() * 4);
  out.confidence.resize(out.depth.size());
  gpu_.download(confidence, out.confidence.data(), out.confidence.size() * 4);
  out.peak_device_bytes = gpu_.allocator().peak_allocated_bytes();
  return out;
}

}  // namespace vkdps::net
