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
#include "net/segment_progress.hpp"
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

// The input and cost-volume sizes of one run.
struct SweepSizes {
  int H, W;       // the input, and the depth map
  int h, w;       // the cost volume
  double sx, sy;  // w / W and h / H
  int labels, views;
  size_t plane;  // h * w
};

SweepSizes sweep_sizes(const DpsnetInput& input, int downscale) {
  SweepSizes s;
  s.H = input.reference.height;
  s.W = input.reference.width;
  s.h = std::max(1, s.H / downscale);
  s.w = std::max(1, s.W / downscale);
  s.sx = static_cast<double>(s.w) / s.W;
  s.sy = static_cast<double>(s.h) / s.H;
  s.labels = input.labels;
  s.views = static_cast<int>(input.sources.size());
  s.plane = static_cast<size_t>(s.h) * s.w;
  return s;
}

struct HostImages {
  std::vector<float> greys;  // the reference's, then each source's, grey levels + 1
  std::vector<float> stats;  // the guide (the reference's grey levels), its box mean and variance
};

// Grey images (+1 offset for the ZNCC validity test) and the guide's
// statistics, which do not depend on the label.
HostImages prepare_host_images(const DpsnetInput& input, const SweepSizes& s, int filter_radius) {
  cv::Mat guide = grey_image(input.reference, s.w, s.h);
  cv::Mat mean_i = box_mean(guide, filter_radius);
  cv::Mat mean_ii = box_mean(guide.mul(guide), filter_radius);
  cv::Mat var_i = mean_ii - mean_i.mul(mean_i);
  HostImages host;
  host.stats = to_vector(guide);
  std::vector<float> mean_v = to_vector(mean_i), var_v = to_vector(var_i);
  host.stats.insert(host.stats.end(), mean_v.begin(), mean_v.end());
  host.stats.insert(host.stats.end(), var_v.begin(), var_v.end());
  host.greys = to_vector(guide + 1.0f);
  for (const auto& source : input.sources) {
    auto g = to_vector(grey_image(source, s.w, s.h) + 1.0f);
    host.greys.insert(host.greys.end(), g.begin(), g.end());
  }
  return host;
}

struct ClassicBuffers {
  vk::Buffer greys, stats;                                  // HostImages
  vk::Buffer warped, cost, mean_p, mean_ip, a, b, scratch;  // one label chunk each
  vk::Buffer filtered;                                      // every label's filtered cost
  vk::Buffer depth, confidence;                             // the input's size
};

// Allocates the buffers of a run whose label chunks hold `volume` floats and
// uploads the host images.
ClassicBuffers create_buffers(GpuContext& gpu, const HostImages& host, const SweepSizes& s, size_t volume) {
  auto buffer = [&](size_t count) { return gpu.create_buffer(count * 4); };
  const size_t pixels = static_cast<size_t>(s.H) * s.W;
  ClassicBuffers buffers{buffer(host.greys.size()),
                         buffer(host.stats.size()),
                         buffer(volume),
                         buffer(volume),
                         buffer(volume),
                         buffer(volume),
                         buffer(volume),
                         buffer(volume),
                         buffer(volume),
                         buffer(s.labels * s.plane),
                         buffer(pixels),
                         buffer(pixels)};
  gpu.upload(buffers.greys, host.greys.data(), host.greys.size() * 4);
  gpu.upload(buffers.stats, host.stats.data(), host.stats.size() * 4);
  return buffers;
}

ops::DeviceSpan span(const vk::Buffer& buffer, size_t count) { return ops::DeviceSpan{buffer.handle(), 0, count}; }

ops::DeviceSpan greys_span(const ClassicBuffers& buffers, const SweepSizes& s) {
  return span(buffers.greys, (static_cast<size_t>(s.views) + 1) * s.plane);
}

// For labels [first_label, first_label + n): source j warped onto the reference's planes
// and its ZNCC cost averaged into `cost` (the first source's written, the others' added).
void record_matching_cost(ops::OpContext& ctx, const DpsnetInput& input, const ClassicOptions& options,
                          const SweepSizes& s, const ClassicBuffers& buffers, int j, int first_label, int n) {
  const size_t count = n * s.plane;
  const ops::DeviceSpan greys = greys_span(buffers, s);
  const auto rel = relative_pose(input.reference.pose, input.sources[j].pose);
  ops::PlaneSweepArgs sweep;
  sweep.reference = greys.sub(0, s.plane);
  sweep.source = greys.sub((j + 1) * s.plane, s.plane);
  sweep.output = span(buffers.warped, count);
  sweep.c_ref = 0;
  sweep.c_src = 1;
  sweep.h = s.h;
  sweep.w = s.w;
  sweep.labels = s.labels;
  sweep.min_depth = input.min_depth;
  sweep.first_label = first_label;
  sweep.label_count = n;
  sweep.geometry = ops::plane_sweep_geometry(scale_intrinsics(input.reference.K, s.sx, s.sy),
                                             scale_intrinsics(input.sources[j].K, s.sx, s.sy), rel.R, rel.t);
  ops::record_plane_sweep(ctx, sweep);
  ops::ZnccCostArgs zncc{greys.sub(0, s.plane),
                         span(buffers.warped, count),
                         span(buffers.cost, count),
                         s.h,
                         s.w,
                         n,
                         options.zncc_radius,
                         j > 0,
                         1.0f / s.views};
  ops::record_zncc_cost(ctx, zncc);
}

// The guided filter of the chunk's cost, written to its labels of `filtered`.
void record_guided_filter(ops::OpContext& ctx, const ClassicOptions& options, const SweepSizes& s,
                          const ClassicBuffers& buffers, int first_label, int n) {
  const size_t count = n * s.plane;
  const ops::DeviceSpan stats = span(buffers.stats, 3 * s.plane);
  const ops::DeviceSpan guide = stats.sub(0, s.plane);
  const ops::DeviceSpan cost = span(buffers.cost, count), mean_p = span(buffers.mean_p, count),
                        mean_ip = span(buffers.mean_ip, count), a = span(buffers.a, count), b = span(buffers.b, count),
                        scratch = span(buffers.scratch, count);
  const int h = s.h, w = s.w, r = options.filter_radius;
  ops::record_box_filter(ctx, cost, mean_p, scratch, n, h, w, r);
  ops::record_box_filter(ctx, cost, mean_ip, scratch, n, h, w, r, &guide);
  ops::record_guided_coefficients(ctx, mean_p, mean_ip, stats, a, b, n, h, w, options.filter_eps);
  // mean(a) and mean(b) overwrite mean(p) and mean(Ip), which are dead by now.
  ops::record_box_filter(ctx, a, mean_p, scratch, n, h, w, r);
  ops::record_box_filter(ctx, b, mean_ip, scratch, n, h, w, r);
  ops::record_guided_output(ctx, mean_p, mean_ip, stats,
                            span(buffers.filtered, s.labels * s.plane).sub(first_label * s.plane, count), n, h, w);
}

// Softmax regression over every label's filtered cost, to the input's size.
void record_regression(ops::OpContext& ctx, const DpsnetInput& input, const ClassicOptions& options,
                       const SweepSizes& s, const ClassicBuffers& buffers) {
  const size_t pixels = static_cast<size_t>(s.H) * s.W;
  ops::DepthRegressionArgs regression{span(buffers.filtered, s.labels * s.plane),
                                      span(buffers.depth, pixels),
                                      s.labels,
                                      s.h,
                                      s.w,
                                      s.H,
                                      s.W,
                                      input.min_depth,
                                      -options.sharpness};
  regression.confidence = span(buffers.confidence, pixels);
  regression.peak = true;
  ops::record_depth_regression(ctx, regression);
}

// The host's part before the submission: a small share of a run's time.
constexpr double kPrepareShare = 0.01;

// The forward, in stages (segments of the submission when `segmented`, for progress): per
// chunk of labels, each source's matching cost, then the guided filter; then the regression.
std::vector<SegmentStage> record_stages(ops::OpContext& ctx, const DpsnetInput& input, const ClassicOptions& options,
                                        const SweepSizes& s, const ClassicBuffers& buffers, int chunk, bool segmented) {
  std::vector<SegmentStage> stages;
  auto end_stage = [&](const char* name, double work) {
    stages.push_back({name, work});
    if (segmented) ctx.recorder.end_segment();
  };
  // A stage's work per label: its share of a forward's time on lavapipe, where the kinds of
  // stage keep their ratio across image sizes and source counts (bench/README.md, "Progress").
  constexpr double kMatchingWork = 4, kFilterWork = 6.5, kRegressionWork = 1;
  for (int l0 = 0; l0 < s.labels; l0 += chunk) {
    const int n = std::min(chunk, s.labels - l0);
    for (int j = 0; j < s.views; ++j) {
      record_matching_cost(ctx, input, options, s, buffers, j, l0, n);
      end_stage("matching", kMatchingWork * n);
    }
    record_guided_filter(ctx, options, s, buffers, l0, n);
    end_stage("filtering", kFilterWork * n);
  }
  record_regression(ctx, input, options, s, buffers);
  end_stage("regression", kRegressionWork * s.labels);
  return stages;
}

ClassicOutputs download_outputs(GpuContext& gpu, const SweepSizes& s, const ClassicBuffers& buffers) {
  ClassicOutputs out;
  out.height = s.H;
  out.width = s.W;
  out.depth.resize(static_cast<size_t>(s.H) * s.W);
  gpu.download(buffers.depth, out.depth.data(), out.depth.size() * 4);
  out.confidence.resize(out.depth.size());
  gpu.download(buffers.confidence, out.confidence.data(), out.confidence.size() * 4);
  out.peak_device_bytes = gpu.allocator().peak_allocated_bytes();
  return out;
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

void ClassicStereo::check_fits(int height, int width, int labels, int sources) const {
  const int h = std::max(1, height / options_.downscale), w = std::max(1, width / options_.downscale);
  const size_t plane = static_cast<size_t>(h) * w;
  // A chunk of labels at a time keeps each volume within one binding and ~32 MiB.
  if (plane > binding_limit()) {
    throw Error(ErrorCode::LimitExceeded, "classic stereo: a " + std::to_string(width) + "x" + std::to_string(height) +
                                              " image is too large for one binding of the device");
  }
  // The regression reads the whole filtered volume through one texel binding.
  const size_t texel_limit = ops::max_texel_binding_elements(gpu_.device());
  if (static_cast<size_t>(labels) * plane > texel_limit)
    throw Error(ErrorCode::LimitExceeded, "classic stereo: " + std::to_string(labels) + " labels of " +
                                              std::to_string(w) + "x" + std::to_string(h) +
                                              " floats exceed the device's " + std::to_string(texel_limit) +
                                              " per texel binding; use fewer labels or a larger downscale");
  // Every view's grey levels are one storage binding.
  if ((static_cast<size_t>(sources) + 1) * plane > ops::max_binding_elements(gpu_.device()))
    throw Error(ErrorCode::LimitExceeded, "classic stereo: " + std::to_string(sources) + " source views of " +
                                              std::to_string(w) + "x" + std::to_string(h) +
                                              " grey levels exceed one binding of the device");
}

ClassicOutputs ClassicStereo::run(const DpsnetInput& input,
                                  const std::function<void(const std::string&, double)>& progress) {
  validate_input(input, "the classic method");
  const SweepSizes s = sweep_sizes(input, options_.downscale);
  check_fits(s.H, s.W, s.labels, s.views);
  gpu_.allocator().reset_peak();
  const HostImages host = prepare_host_images(input, s, options_.filter_radius);
  const int chunk = static_cast<int>(std::min<size_t>(s.labels, binding_limit() / s.plane));
  const ClassicBuffers buffers = create_buffers(gpu_, host, s, chunk * s.plane);
  if (progress) progress("prepare", kPrepareShare);

  vk::CommandRecorder recorder(gpu_.device());
  ops::OpContext ctx{gpu_.device(), gpu_.pipelines(), recorder};
  recorder.begin();
  const std::vector<SegmentStage> stages = record_stages(ctx, input, options_, s, buffers, chunk, progress != nullptr);
  recorder.submit();
  if (progress) {
    double work = 0;
    for (const SegmentStage& stage : stages) work += stage.work;
    wait_reporting_stages(recorder, stages, work * kPrepareShare / (1 - kPrepareShare), progress);
  } else {
    recorder.wait();
  }
  return download_outputs(gpu_, s, buffers);
}

}  // namespace vkdps::net
