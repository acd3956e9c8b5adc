// vkdps: the command line. Uses only the public API (vkdps/vkdps.hpp), the
// file-format libraries (src/io, src/weights), and net/random_weights.hpp for
// make-weights.
//
// Exit codes: 0 success, 2 bad input or arguments, 1 runtime failure (no
// device, out of memory, device lost, I/O).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <charconv>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include "cli/numbers.hpp"
#include "util/atomic_file.hpp"
#include "util/paths.hpp"
#include "util/bounded_file.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "io/metrics.hpp"
#include "io/npy.hpp"
#include "vkdps/io/scene.hpp"
#include "recon/reconstruct.hpp"
#include "recon/scale_estimate.hpp"
#include "recon/scene_eval.hpp"
#include "recon/view_selection.hpp"
#include "vkdps/vkdps.hpp"
#include "net/dpsnet_weights.hpp"
#include "net/random_weights.hpp"
#include "weights/checkpoint_conversion.hpp"
#include "weights/weights_file.hpp"

namespace fs = std::filesystem;

namespace {

int exit_code_for(vkdps::ErrorCode code) {
  switch (code) {
    case vkdps::ErrorCode::InvalidArgument:
    case vkdps::ErrorCode::InvalidInput:
      return 2;
    default:
      return 1;
  }
}

class Progress {
 public:
  explicit Progress(bool quiet) : quiet_(quiet), start_(std::chrono::steady_clock::now()) {}
  double elapsed() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  void line(const std::string& stage, const std::string& detail = "") const {
    if (quiet_) return;
    std::fprintf(stderr, "[%7.2fs] %s%s%s\n", elapsed(), stage.c_str(), detail.empty() ? "" : ": ", detail.c_str());
  }

 private:
  bool quiet_;
  std::chrono::steady_clock::time_point start_;
};

// A count with thousands separators: 4185760 -> "4,185,760".
std::string with_commas(uint64_t value) {
  const std::string digits = std::to_string(value);
  std::string out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return out;
}

std::string mib(uint64_t bytes) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.0f MiB", bytes / 1048576.0);
  return text;
}

// A command's exit code, or 1 when anything it printed did not reach standard output (a
// full disk, /dev/full): a result that was never written is no success. Results are short
// and stdout is fully buffered when it is not a terminal, so the write that fails is usually
// this flush, and its errno the reason.
int finish_stdout(int code) {
  errno = 0;
  const bool flushed = static_cast<bool>(std::cout.flush()) && std::fflush(stdout) == 0 && !std::ferror(stdout);
  if (flushed) return code;
  std::fprintf(stderr, "vkdps: writing to standard output failed%s%s\n", errno ? ": " : "",
               errno ? std::strerror(errno) : "");
  return code == 0 ? 1 : code;
}

// ---------------------------------------------------------------- devices

int cmd_devices() {
  auto devices = vkdps::Context::list_devices();
  if (devices.empty()) {
    std::fprintf(stderr, "vkdps: no Vulkan device found (install mesa-vulkan-drivers for lavapipe)\n");
    return 1;
  }
  std::printf("%-5s %-11s %-10s %-40s %s\n", "index", "type", "memory", "name", "driver");
  for (const auto& d : devices)
    std::printf("%-5u %-11s %-10s %-40s %s\n", d.index, d.type.c_str(), mib(d.memory_bytes).c_str(), d.name.c_str(),
                d.driver.c_str());
  return 0;
}

// ---------------------------------------------------------------- tune

struct TuneArgs {
  std::string device, size;
};

// Exit 1 when a candidate computed something else than the default kernel: the driver
// miscompiles it (the cache is written all the same, without it).
int cmd_tune(const TuneArgs& a) {
  int width = 320, height = 240;
  if (!a.size.empty()) vkdps::cli::parse_size(a.size, "--size", &width, &height);
  vkdps::ContextOptions options;
  options.device = a.device;
  vkdps::Context context(options);
  std::fprintf(stderr, "vkdps tune: %s (%s), the convs of a %dx%d DPSNet forward\n", context.device().name.c_str(),
               context.device().driver.c_str(), width, height);
  const vkdps::TuneResult result = vkdps::tune_kernels(context, width, height);
  std::printf("%-24s %-28s %9s %11s  %s\n", "conv", "kernel", "first s", "steady ms", "");
  bool all_agree = true;
  for (const auto& t : result.timings) {
    std::printf("%-24s %-28s %9.2f %11.2f  %s\n", t.conv.c_str(), t.kernel.c_str(), t.first_seconds, t.steady_ms,
                t.chosen   ? "chosen"
                : t.agrees ? ""
                           : "DISAGREES with the default kernel");
    all_agree = all_agree && t.agrees;
  }
  std::fflush(stdout);
  std::fprintf(stderr, "vkdps tune: %.1f s; the winners are in %s\n", result.seconds, result.cache_path.c_str());
  return all_agree ? 0 : 1;
}

// ---------------------------------------------------------------- convert

struct ConvertArgs {
  std::string checkpoint, output;
  bool fp16 = false;
};

// The checkpoint is read and converted here, in C++: no Python starts and
// nothing in the file runs (src/weights/checkpoint_conversion.hpp).
int cmd_convert(const ConvertArgs& a) {
  vkdps::check_output_file(a.output);  // before the work, as well as at the write
  vkdps::check_not_same_file(a.output, a.checkpoint, "checkpoint");
  const std::vector<uint8_t> bytes = vkdps::read_file_bounded(a.checkpoint, vkdps::kMaxCheckpointBytes, "a checkpoint");
  const std::vector<vkdps::WeightTensor> tensors = vkdps::net::convert_dpsnet_checkpoint(bytes, a.fp16, a.checkpoint);
  const std::vector<uint8_t> file = vkdps::WeightsFile::serialize(vkdps::WeightsHeader{}, tensors, a.fp16);
  vkdps::write_file_atomically(a.output, file);
  size_t parameters = 0;
  for (const auto& tensor : tensors) parameters += tensor.values.size();
  std::printf("wrote %s: %zu tensors, %s parameters, %s bytes (%s)\n", a.output.c_str(), tensors.size(),
              with_commas(parameters).c_str(), with_commas(file.size()).c_str(), a.fp16 ? "float16" : "float32");
  return 0;
}

// ---------------------------------------------------------------- make-weights

struct MakeWeightsArgs {
  std::string output;
  uint32_t seed = 11;
  bool fp16 = false;
};

int cmd_make_random_weights(const MakeWeightsArgs& a) {
  vkdps::check_output_file(a.output);
  const auto tensors = vkdps::net::random_dpsnet_weights(a.seed).tensors();
  const std::vector<uint8_t> file = vkdps::WeightsFile::serialize(vkdps::WeightsHeader{}, tensors, a.fp16);
  vkdps::write_file_atomically(a.output, file);
  std::printf("wrote %s: random DPSNet weights (seed %u), %s bytes (%s); useless for depth\n", a.output.c_str(), a.seed,
              with_commas(file.size()).c_str(), a.fp16 ? "float16" : "float32");
  return 0;
}

// ---------------------------------------------------------------- run

struct RunArgs {
  std::string scene, outdir, weights, ref, size, device;
  vkdps::Method method = vkdps::Method::Dpsnet;
  std::vector<std::string> sources;
  int labels = vkdps::kDefaultLabels;
  float min_depth = vkdps::kDefaultMinDepth;
  bool min_depth_given = false;  // else a COLMAP model's sparse points set it
  double scale = 0;              // --scale: the model's metres per unit; 0 when not given
  bool quiet = false, also_initial = false;
};

// --size: every image is resized to it; 0 x 0 when not given (each image keeps its size).
struct ResizeTarget {
  int width = 0, height = 0;
};

// DPSNet needs weights and the weights-free methods refuse them, before anything is read.
void check_method_arguments(const RunArgs& a) {
  const bool weights_free = a.method != vkdps::Method::Dpsnet;
  if (a.weights.empty() && !weights_free)
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument,
                       "give --weights FILE for DPSNet, or --method classic or patchmatch");
  if (!a.weights.empty() && weights_free)
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument,
                       "--weights and --method " + std::string(vkdps::method_name(a.method)) + " exclude each other");
  if (a.also_initial && weights_free)
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, "--also-initial needs DPSNet (--weights)");
}

// The nearest-plane parameter of a run and where it came from: --min-depth,
// the reference's sparse points (a COLMAP model's units, whatever they are),
// those of its sources that it sees when it has too few of its own, or the
// released model's metric default.
struct Sweep {
  float min_depth = 0;
  std::string origin;
};

Sweep choose_sweep(const RunArgs& a, const vkdps::io::Scene& scene, size_t reference,
                   const std::vector<size_t>& sources, ResizeTarget target,
                   const std::vector<vkdps::recon::SparsePoint>& points) {
  if (a.min_depth_given) return {a.min_depth, "--min-depth"};
  char origin[240];
  const std::string& name = scene.views[reference].name;
  if (const auto range = vkdps::recon::sparse_depth_range(scene, reference, points)) {
    std::snprintf(origin, sizeof origin, "%zu sparse points of %s (2nd-98th percentile %.4g to %.4g)", range->points,
                  name.c_str(), range->near, range->far);
    return {static_cast<float>(vkdps::recon::min_depth_for(*range, a.labels)), origin};
  }
  if (!points.empty() && !sources.empty()) {
    const auto size = vkdps::recon::view_size(scene.views[reference], target.width, target.height);
    if (const auto range = vkdps::recon::neighbour_depth_range(scene, reference, size, sources, points)) {
      std::snprintf(origin, sizeof origin, "%zu sparse points of the sources in %s (2nd-98th percentile %.4g to %.4g)",
                    range->points, name.c_str(), range->near, range->far);
      return {static_cast<float>(vkdps::recon::min_depth_for(*range, a.labels)), origin};
    }
  }
  return {a.min_depth, scene.format == "colmap"
                           ? "the metric default (fewer than " + std::to_string(vkdps::recon::kMinRangePoints) +
                                 " sparse points of the reference and its sources)"
                           : "the metric default"};
}

// The views a run uses, and how the defaults among them were chosen (for the load line;
// empty when the views are the given or the first ones).
struct ViewChoice {
  vkdps::io::ViewSelection selection;
  std::string chosen;
};

// A COLMAP model lists its images in registration order, which says nothing
// about which view to use: with sparse points, the default reference is the
// view that sees the most of them (the first by name on a tie).
ViewChoice choose_reference(const RunArgs& a, const vkdps::io::Scene& scene,
                            const std::vector<vkdps::recon::SparsePoint>& points) {
  ViewChoice choice{vkdps::io::select_views(scene, a.ref, a.sources), ""};
  if (!a.ref.empty() || points.size() < vkdps::recon::kMinRangePoints) return choice;
  std::vector<size_t> seen(scene.views.size(), 0);
  for (const auto& point : points)
    for (size_t view : point.views) ++seen[view];
  size_t best = 0;
  for (size_t i = 1; i < scene.views.size(); ++i) {
    if (seen[i] > seen[best] || (seen[i] == seen[best] && scene.views[i].name < scene.views[best].name)) best = i;
  }
  choice.selection = vkdps::io::select_views(scene, scene.views[best].name, a.sources);
  choice.chosen = " (the view that sees the most sparse points, " + std::to_string(seen[best]) + ")";
  return choice;
}

// The reference's best neighbours, chosen as reconstruct chooses them: at most as many as
// reconstruct's default --neighbours for the method, none when it finds none.
std::vector<size_t> best_neighbours(const RunArgs& a, const vkdps::io::Scene& scene, size_t reference,
                                    ResizeTarget target, const std::vector<vkdps::recon::SparsePoint>& points) {
  const auto sizes = vkdps::recon::view_sizes(scene, target.width, target.height);
  vkdps::recon::ViewSelectionOptions options;
  const float min_depth = choose_sweep(a, scene, reference, {}, target, points).min_depth;
  options.min_depth = a.labels * static_cast<double>(min_depth) / (a.labels - 1);
  options.max_depth = a.labels * static_cast<double>(min_depth);
  if (a.method == vkdps::Method::PatchMatch) {
    options.pose_angle_deg = vkdps::recon::kPatchMatchPoseAngleDeg;
    options.points_angle_deg = vkdps::recon::kPatchMatchPointsAngleDeg;
  }
  const auto pairs = vkdps::recon::select_neighbours(scene, sizes, points, {reference}, options);
  const size_t most = static_cast<size_t>(vkdps::recon::default_neighbours(a.method));
  std::vector<size_t> neighbours;
  for (size_t k = 0; k < pairs.front().neighbours.size() && k < most; ++k)
    neighbours.push_back(pairs.front().neighbours[k].view);
  return neighbours;
}

// The reference and its sources: the given ones, else the defaults. With a chosen reference the
// sources are its best neighbours, and so they are for PatchMatch, which takes at most
// kPatchMatchMaxSources of them, rather than every other view.
ViewChoice choose_views(const RunArgs& a, const vkdps::io::Scene& scene,
                        const std::vector<vkdps::recon::SparsePoint>& points, ResizeTarget target) {
  ViewChoice choice = choose_reference(a, scene, points);
  const bool too_many = a.method == vkdps::Method::PatchMatch &&
                        choice.selection.sources.size() > static_cast<size_t>(vkdps::recon::kPatchMatchMaxSources);
  if ((choice.chosen.empty() && !too_many) || !a.sources.empty()) return choice;
  const std::vector<size_t> neighbours = best_neighbours(a, scene, choice.selection.reference, target, points);
  if (neighbours.empty()) return choice;
  choice.selection.sources = neighbours;
  choice.chosen += neighbours.size() == 1
                       ? std::string(", its best neighbour as the source")
                       : ", its " + std::to_string(neighbours.size()) + " best neighbours as sources";
  return choice;
}

// The decoded images of a run's views, resized to --size, with their intrinsics scaled to match.
struct LoadedViews {
  std::vector<size_t> order;  // indices into the scene's views: the reference, then the sources
  std::vector<vkdps::io::RgbImage> images;
  std::vector<std::array<double, 9>> intrinsics;
};

LoadedViews load_views(const vkdps::io::Scene& scene, const vkdps::io::ViewSelection& selection, ResizeTarget target) {
  LoadedViews loaded;
  loaded.order = {selection.reference};
  loaded.order.insert(loaded.order.end(), selection.sources.begin(), selection.sources.end());
  for (size_t index : loaded.order) {
    const auto& view = scene.views[index];
    auto image = vkdps::io::read_image(view.image_path);
    vkdps::io::check_image_size(view, image.width, image.height);
    auto K = view.K;
    if (target.width > 0 && (image.width != target.width || image.height != target.height)) {
      K = vkdps::resized_intrinsics(K, image.width, image.height, target.width, target.height);
      image = vkdps::io::resize_image(image, target.width, target.height);
    }
    loaded.images.push_back(std::move(image));
    loaded.intrinsics.push_back(K);
  }
  return loaded;
}

// The progress line that names the scene, the views and their size.
std::string describe_views(const RunArgs& a, const vkdps::io::Scene& scene, const LoadedViews& views,
                           const std::string& chosen) {
  std::string source_names;
  for (size_t i = 1; i < views.order.size(); ++i)
    source_names += (i > 1 ? ", " : "") + scene.views[views.order[i]].name;
  return scene.format + " scene " + a.scene + ", reference " + scene.views[views.order[0]].name + chosen +
         ", sources " + source_names + ", " + std::to_string(views.images[0].width) + "x" +
         std::to_string(views.images[0].height);
}

// The request borrows the loaded images' pixels: `views` outlives it.
vkdps::DepthRequest make_request(const RunArgs& a, float min_depth, const vkdps::io::Scene& scene,
                                 const LoadedViews& views) {
  vkdps::DepthRequest request;
  request.labels = a.labels;
  request.min_depth = min_depth;
  request.initial_depth = a.also_initial;
  for (size_t i = 0; i < views.order.size(); ++i) {
    const auto& image = views.images[i];
    vkdps::View view{{image.width, image.height, image.rgb.data()},
                     {views.intrinsics[i], scene.views[views.order[i]].pose}};
    if (i == 0)
      request.reference = view;
    else
      request.sources.push_back(view);
  }
  return request;
}

// None for the weights-free methods.
std::shared_ptr<const vkdps::Weights> load_weights(const std::string& path, const Progress& progress) {
  if (path.empty()) return nullptr;
  auto weights = vkdps::Weights::load(path);
  progress.line("weights", path);
  return weights;
}

// Created before the work, so a folder that cannot be made fails before it, not after it.
void create_output_folder(const std::string& dir) {
  std::error_code mkdir_error;
  fs::create_directories(dir, mkdir_error);
  if (mkdir_error) {
    throw vkdps::Error(vkdps::ErrorCode::Io, dir + ": cannot create the output folder: " + mkdir_error.message());
  }
}

std::shared_ptr<vkdps::Context> open_context(const RunArgs& a, const Progress& progress) {
  vkdps::ContextOptions options;
  options.device = a.device;
  options.method = a.method;
  auto context = std::make_shared<vkdps::Context>(options);
  progress.line("device", context->device().name + " (" + context->device().driver + ")");
  return context;
}

// The progress line with the depth range searched: PatchMatch's is continuous, the plane
// sweeps' is `labels` planes and infinity.
std::string describe_sweep(const RunArgs& a, const vkdps::io::Scene& scene, const Sweep& sweep) {
  const float min_depth = sweep.min_depth;
  char planes[200];
  if (a.method == vkdps::Method::PatchMatch)
    std::snprintf(planes, sizeof(planes), "depth range %.4g to %.4g%s (continuous), from %s",
                  a.labels * min_depth / (a.labels - 1), a.labels * min_depth, scene.metric() ? " m" : " (model units)",
                  sweep.origin.c_str());
  else
    std::snprintf(planes, sizeof(planes), "%d labels, depth planes %.4g to %.4g%s plus infinity, from %s", a.labels,
                  a.labels * min_depth / (a.labels - 1), a.labels * min_depth, scene.metric() ? " m" : " (model units)",
                  sweep.origin.c_str());
  return planes;
}

// The forward, with its progress, the warnings about its depth, and its stages' device time.
vkdps::DepthResult run_forward(vkdps::DepthEstimator& estimator, const vkdps::DepthRequest& request,
                               const Progress& progress) {
  auto result = estimator.run(request, [&](const std::string& stage, double fraction) {
    progress.line(stage, std::to_string(static_cast<int>(std::lround(100 * fraction))) + "% of the forward done");
  });
  for (const std::string& warning : vkdps::io::check_sweep_depth(result.depth, request.labels, request.min_depth))
    std::fprintf(stderr, "vkdps: warning: %s\n", warning.c_str());
  // The forward is one submission, so its stages are reported with their
  // device time once it has completed.
  for (const auto& [stage, seconds] : result.stage_seconds) {
    char detail[64];
    std::snprintf(detail, sizeof(detail), "%.2f s on the device", seconds);
    progress.line(stage, detail);
  }
  return result;
}

// `confidence`, where given, picks the pixels the colour range is taken from.
void write_outputs(const std::string& dir, const std::string& prefix, const vkdps::DepthMap& depth,
                   const vkdps::DepthMap* confidence, const vkdps::io::SceneView& view, const std::array<double, 9>& K,
                   const vkdps::io::RgbImage& colour, const std::string& unit, const Progress& progress) {
  const std::string base = (fs::path(dir) / prefix).string();
  vkdps::io::write_depth_npy(base + ".npy", depth);
  vkdps::io::write_depth_pfm(base + ".pfm", depth);
  const std::string clamped =
      vkdps::io::png_depth_limit_warning(prefix + ".png", vkdps::io::write_depth_png_mm(base + ".png", depth), unit);
  if (!clamped.empty()) std::fprintf(stderr, "vkdps: warning: %s\n", clamped.c_str());
  auto [lo, hi] = vkdps::io::depth_colour_range(depth, 0.5f, 10.0f, confidence);
  vkdps::io::write_depth_color_png(base + "_color.png", depth, lo, hi, unit);
  std::string ply = (fs::path(dir) / (prefix == "depth" ? "points.ply" : prefix + "_points.ply")).string();
  vkdps::io::write_point_cloud_ply(ply, depth, K, view.pose, colour, true);
  progress.line("write", prefix + ".{npy,pfm,png}, " + prefix + "_color.png, " + fs::path(ply).filename().string());
}

// The whole set is written first, then moved in: a failure (a full disk)
// leaves the folder's previous outputs as they were.
void write_run_outputs(const RunArgs& a, const vkdps::io::Scene& scene, const LoadedViews& views,
                       const vkdps::DepthResult& result, const Progress& progress) {
  // A COLMAP model's units are its own: metres only if its poses are.
  const std::string unit = vkdps::io::depth_unit(scene);
  vkdps::StagedOutputs outputs(a.outdir);
  const std::string& staging = outputs.staging();
  const auto& ref_view = scene.views[views.order[0]];
  const vkdps::DepthMap& depth = result.depth;  // masked by the estimator
  const vkdps::DepthMap& confidence = result.confidence;
  const vkdps::DepthMap& normals = result.normals;
  write_outputs(staging, "depth", depth, &confidence, ref_view, views.intrinsics[0], views.images[0], unit, progress);
  const std::string confidence_base = (fs::path(staging) / "confidence").string();
  vkdps::io::write_depth_npy(confidence_base + ".npy", confidence);
  vkdps::io::write_unit_png(confidence_base + ".png", confidence);
  progress.line("write", "confidence.{npy,png}");
  if (!normals.values.empty()) {
    const int width = views.images[0].width, height = views.images[0].height;
    vkdps::write_npy_f32((fs::path(staging) / "normal.npy").string(),
                         {3, static_cast<size_t>(height), static_cast<size_t>(width)}, normals.values.data());
    progress.line("write", "normal.npy (3 x height x width, camera frame)");
  }
  if (a.also_initial)
    write_outputs(staging, "initial_depth", result.initial_depth, nullptr, ref_view, views.intrinsics[0],
                  views.images[0], unit, progress);
  outputs.commit();
  progress.line("write", "the set moved into " + a.outdir);
}

// The run's summary line; exit 1 when the validation layer reported anything.
int report_run(const vkdps::DepthEstimator& estimator, const vkdps::Context& context,
               const vkdps::DepthRequest& request, const vkdps::DepthResult& result, const Progress& progress,
               double before_run) {
  std::fprintf(stderr,
               "vkdps: %s on %s, %dx%d, %d labels, %zu source view(s): %.2f s (depth %.2f s), peak device memory "
               "%s%s\n",
               estimator.method(), context.device().name.c_str(), request.reference.image.width,
               request.reference.image.height, request.labels, request.sources.size(), progress.elapsed(),
               progress.elapsed() - before_run, mib(result.peak_device_bytes).c_str(),
               context.validation_enabled() ? ", Khronos validation layer on" : "");
  if (size_t messages = context.validation_message_count()) {
    std::fprintf(stderr, "vkdps: the Vulkan validation layer reported %zu message(s)\n", messages);
    return 1;
  }
  return 0;
}

// The run's size, from the images' headers, checked to fit the estimator before any image is
// decoded: four 8192 x 8192 PNGs of a few hundred KB each would otherwise take gigabytes of
// host memory before the device refused them.
void check_run_fits(const vkdps::DepthEstimator& estimator, const vkdps::io::Scene& scene,
                    const vkdps::io::ViewSelection& selection, ResizeTarget target, int labels) {
  const vkdps::io::SceneView& reference = scene.views[selection.reference];
  const vkdps::recon::ViewSize size = vkdps::recon::view_size(reference, target.width, target.height);
  for (size_t source : selection.sources) {
    // Views of another size would be refused by the run, but only once all were decoded.
    const vkdps::recon::ViewSize other = vkdps::recon::view_size(scene.views[source], target.width, target.height);
    if (other.width != size.width || other.height != size.height)
      throw vkdps::Error(vkdps::ErrorCode::InvalidInput,
                         scene.views[source].image_path + ": " + std::to_string(other.width) + "x" +
                             std::to_string(other.height) + ", not the reference's " + std::to_string(size.width) +
                             "x" + std::to_string(size.height) +
                             "; every view of a run is one size (--size WIDTHxHEIGHT resizes them all)");
  }
  try {
    estimator.check_fits(size.width, size.height, labels, static_cast<int>(selection.sources.size()));
  } catch (const vkdps::Error& e) {
    if (e.code() != vkdps::ErrorCode::LimitExceeded) throw;
    throw vkdps::Error(vkdps::ErrorCode::LimitExceeded, "reference " + reference.name + ": " + e.what());
  }
}

int cmd_run(const RunArgs& a) {
  Progress progress(a.quiet);
  vkdps::check_output_directory(a.outdir);  // before the work
  vkdps::check_output_apart(a.outdir, "the output folder", a.scene, "the scene", true);
  check_method_arguments(a);
  ResizeTarget target;
  if (!a.size.empty()) vkdps::cli::parse_size(a.size, "--size", &target.width, &target.height);

  auto scene = vkdps::io::load_scene(a.scene);
  if (a.scale > 0) vkdps::io::rescale(scene, a.scale);
  const auto points = vkdps::recon::read_sparse_points(scene);
  const ViewChoice choice = choose_views(a, scene, points, target);
  const Sweep sweep = choose_sweep(a, scene, choice.selection.reference, choice.selection.sources, target, points);

  // Weights are checked before the device is opened, so a bad file fails fast; the images are
  // decoded once the estimator has said their size fits.
  const auto weights = load_weights(a.weights, progress);
  const auto context = open_context(a, progress);
  auto estimator = vkdps::DepthEstimator::create(context, a.method, weights);
  check_run_fits(estimator, scene, choice.selection, target, a.labels);
  const LoadedViews views = load_views(scene, choice.selection, target);
  progress.line("load", describe_views(a, scene, views, choice.chosen));
  const vkdps::DepthRequest request = make_request(a, sweep.min_depth, scene, views);
  create_output_folder(a.outdir);
  progress.line("sweep", describe_sweep(a, scene, sweep));
  const double before_run = progress.elapsed();
  const vkdps::DepthResult result = run_forward(estimator, request, progress);
  write_run_outputs(a, scene, views, result, progress);
  return report_run(estimator, *context, request, result, progress, before_run);
}

// ---------------------------------------------------------------- reconstruct, fuse, eval-scene

int cmd_reconstruct(const vkdps::recon::ReconstructOptions& options) {
  vkdps::check_output_directory(options.out);  // before the work
  return vkdps::recon::reconstruct(options).exit_code();
}

struct FuseArgs {
  std::string dir;
  vkdps::recon::FusionOptions options;
  bool quiet = false;
};

int cmd_fuse(const FuseArgs& a) {
  const size_t points = vkdps::recon::fuse_output(a.dir, a.options, a.quiet).points;
  std::fprintf(stderr, "vkdps fuse: %zu points\n", points);
  return 0;
}

struct EvalSceneArgs {
  std::string out, scene;
  vkdps::recon::SceneEvalOptions options;
  bool json = false;
};

int cmd_eval_scene(const EvalSceneArgs& a) {
  const auto result = vkdps::recon::evaluate_scene(a.out, a.scene, a.options);
  std::cout << (a.json ? vkdps::recon::scene_eval_json(result, a.options)
                       : vkdps::recon::scene_eval_table(result, a.options))
            << '\n';
  return 0;
}

// ---------------------------------------------------------------- scale

struct ScaleArgs {
  std::string input;                  // a reconstruction folder, or a scene for --reference
  std::vector<std::string> distance;  // VIEW U1,V1 U2,V2 METRES
  std::string reference, output;
};

// A finite number, the whole of `text`; refused naming `what`.
double parse_real(const std::string& text, const std::string& what) {
  double value = 0;
  const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || status != std::errc() || end != text.data() + text.size() || !std::isfinite(value))
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, what + ": '" + text + "' is not a finite number");
  return value;
}

// "U,V": a pixel of the image, pixel centres at integers.
vkdps::recon::ImagePoint parse_image_point(const std::string& text, const std::string& what) {
  const size_t comma = text.find(',');
  if (comma == std::string::npos)
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, what + ": '" + text + "' is not U,V (two numbers, pixels)");
  return {parse_real(text.substr(0, comma), what + " U"), parse_real(text.substr(comma + 1), what + " V")};
}

vkdps::recon::KnownDistance parse_distance(const std::vector<std::string>& fields) {
  vkdps::recon::KnownDistance distance;
  distance.view = fields[0];
  distance.points = {parse_image_point(fields[1], "--distance point 1"),
                     parse_image_point(fields[2], "--distance point 2")};
  distance.metres = parse_real(fields[3], "--distance METRES");
  if (!(distance.metres > 0))
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, "--distance METRES: '" + fields[3] + "' is not positive");
  return distance;
}

// The scale, the command that uses it, and the file written with -o.
void report_scale(const ScaleArgs& a, double metres_per_unit, const std::string& scene, const std::string& json) {
  std::printf("metres per unit: %.9g\nuse it: vkdps reconstruct %s -o OUT_M --scale %.9g\n", metres_per_unit,
              scene.c_str(), metres_per_unit);
  if (a.output.empty()) return;
  vkdps::recon::write_scale_file(a.output, json, scene);
  std::printf("wrote %s (--scale %s reads it)\n", a.output.c_str(), a.output.c_str());
}

int cmd_scale_distance(const ScaleArgs& a) {
  const vkdps::recon::KnownDistance distance = parse_distance(a.distance);
  const vkdps::recon::DistanceScale scale = vkdps::recon::scale_from_distance(a.input, distance);
  for (int i = 0; i < 2; ++i) {
    const auto& p = scale.points[i];
    std::printf("point %d (%g, %g) of %s: depth %.6g units (median of %zu pixels), at (%.6g, %.6g, %.6g)\n", i + 1,
                distance.points[i].u, distance.points[i].v, distance.view.c_str(), p.depth, p.samples, p.world[0],
                p.world[1], p.world[2]);
  }
  std::printf("distance in the model: %.9g units, known: %.9g m\n", scale.model_distance, distance.metres);
  if (scale.recorded_scale > 0)
    std::printf("(%s was made with --scale %.9g; the scale below is the scene file's, as --scale takes it)\n",
                a.input.c_str(), scale.recorded_scale);
  std::fflush(stdout);
  report_scale(a, scale.metres_per_unit, scale.scene, vkdps::recon::distance_scale_json(scale, distance, a.input));
  return 0;
}

int cmd_scale_reference(const ScaleArgs& a) {
  // A reconstruction folder stands for the scene it was made from.
  std::string scene_path = a.input;
  if (fs::is_regular_file(fs::path(a.input) / "reconstruct.json"))
    scene_path = vkdps::recon::read_reconstruction_record((fs::path(a.input) / "reconstruct.json").string()).scene;
  if (!a.output.empty()) vkdps::recon::check_scale_file_output(a.output, scene_path);  // before the work
  const vkdps::io::Scene scene = vkdps::io::load_scene(scene_path);                    // the file's units: --scale's S
  const auto centres = vkdps::recon::read_reference_centres(a.reference);
  const vkdps::recon::ReferenceScale scale = vkdps::recon::scale_from_reference(scene, centres, a.reference);
  std::printf("%zu images of %s fitted to %s (scale, rotation, shift):\n", centres.size(), scene_path.c_str(),
              a.reference.c_str());
  for (size_t i = 0; i < centres.size(); ++i)
    std::printf("  %-32s residual %.4g m\n", centres[i].name.c_str(), scale.residual_metres[i]);
  std::printf("RMS residual: %.4g m\n", scale.rms_metres);
  std::fflush(stdout);
  report_scale(a, scale.metres_per_unit, scene_path,
               vkdps::recon::reference_scale_json(scale, centres, scene_path, a.reference));
  return 0;
}

int cmd_scale(const ScaleArgs& a) {
  if (a.distance.empty() == a.reference.empty())
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument,
                       "give one of --distance VIEW U1,V1 U2,V2 METRES and --reference FILE");
  if (!a.output.empty()) vkdps::check_output_file(a.output);  // before the work
  return a.distance.empty() ? cmd_scale_reference(a) : cmd_scale_distance(a);
}

// ---------------------------------------------------------------- eval

struct EvalArgs {
  std::string pred, gt;
  double min_depth = vkdps::io::kEvaluatedMinDepth, max_depth = vkdps::io::kEvaluatedMaxDepth;
  std::string align = "none";
  bool json = false;
};

int cmd_eval(const EvalArgs& a) {
  if (!(a.min_depth < a.max_depth)) {
    throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, "--min-depth " + CLI::detail::to_string(a.min_depth) +
                                                              " must be less than --max-depth " +
                                                              CLI::detail::to_string(a.max_depth));
  }
  const auto metrics = vkdps::io::evaluate_prediction(vkdps::io::read_depth(a.pred), vkdps::io::read_depth(a.gt),
                                                      a.min_depth, a.max_depth, a.align == "median");
  // No std::endl: the result stays in the buffer until finish_stdout writes and checks it.
  std::cout << (a.json ? vkdps::io::metrics_json(metrics) : vkdps::io::metrics_table(metrics)) << '\n';
  return 0;
}

// ---------------------------------------------------------------- options

// A number within [lowest, highest], or (lowest, highest] when `open_below`.
// CLI11's own checks let NaN through: every comparison with it is false.
CLI::Validator number_in(double lowest, double highest, bool open_below) {
  const std::string range =
      (open_below ? "(" : "[") + CLI::detail::to_string(lowest) + ", " + CLI::detail::to_string(highest) + "]";
  return CLI::Validator(
      [=](std::string& text) -> std::string {
        double value = 0;
        if (!CLI::detail::lexical_cast(text, value) || !std::isfinite(value) || value > highest ||
            (open_below ? value <= lowest : value < lowest)) {
          return "'" + text + "' is not a number in " + range;
        }
        return "";
      },
      "NUMBER in " + range);
}
const CLI::Validator kPositive = number_in(0, 1e30, true);
const CLI::Validator kNonNegative = number_in(0, 1e30, false);
const CLI::Validator kProbability = number_in(0, 1, false);
// The nearest plane: the farthest finite plane is labels times it, so this
// keeps every plane finite and the scene within planet scale.
const CLI::Validator kMinDepth = number_in(0, 1e4, true);

// --scale: a number in (0, 1e30], or else the path of a file that `vkdps scale -o` wrote,
// rewritten to the number it holds (a file that is not one is refused, named).
const CLI::Validator kScale(
    [](std::string& text) -> std::string {
      double value = 0;
      if (CLI::detail::lexical_cast(text, value)) return kPositive(text);
      try {
        value = vkdps::recon::read_scale_file(text);
      } catch (const vkdps::Error& e) {
        return e.what();
      }
      char number[32];
      std::snprintf(number, sizeof number, "%.17g", value);
      text = number;
      return "";
    },
    "NUMBER or FILE");

// A whole number within [lowest, highest], written in plain decimal. CLI11 alone reads integers
// with strtoll in base 0 (010 is 8, 0x40 is 64) and takes leading blanks; the text is rewritten
// to the plain value it was checked as (a transform, not a check, whose text CLI11 would not
// keep), which CLI11 then converts.
CLI::Validator integer_in(int64_t lowest, int64_t highest) {
  const std::string range = "[" + std::to_string(lowest) + ", " + std::to_string(highest) + "]";
  return CLI::Validator(
      [=](std::string& text) -> std::string {
        int64_t value = 0;
        if (!vkdps::cli::parse_integer(text, lowest, highest, &value))
          return "'" + text + "' is not a whole number in " + range;
        text = std::to_string(value);
        return "";
      },
      "INTEGER in " + range);
}
const CLI::Validator kLabels = integer_in(2, 1024);

// A path or name given as "" would otherwise mean the default (the first view for --ref, no
// weights) or reach the file system as a path that names nothing.
const CLI::Validator kNonEmpty(
    [](std::string& text) -> std::string { return text.empty() ? "an empty value names nothing" : ""; }, "TEXT");

// The filter's thresholds (recon/fusion.hpp), shared by reconstruct and fuse.
void add_fusion_options(CLI::App* app, vkdps::recon::FusionOptions& o) {
  app->add_option("--min-confidence", o.min_confidence, "fusion: least confidence a pixel needs")
      ->check(kProbability)
      ->capture_default_str();
  app->add_option("--min-consistent", o.min_consistent, "fusion: neighbours that must agree with a pixel")
      ->transform(integer_in(0, 64))
      ->capture_default_str();
  app->add_option("--max-depth-error", o.max_relative_depth_error,
                  "fusion: largest relative depth difference after reprojection")
      ->check(kPositive)
      ->capture_default_str();
  app->add_option("--max-reprojection-error", o.max_reprojection_error, "fusion: largest reprojection error in pixels")
      ->check(kPositive)
      ->capture_default_str();
  app->add_option("--outlier-neighbours", o.outlier_neighbours,
                  "fused.ply: nearest points whose mean distance tells an outlier; 0 keeps every point")
      ->transform(integer_in(0, 64))
      ->capture_default_str();
  app->add_option("--outlier-std-ratio", o.outlier_std_ratio,
                  "fused.ply: standard deviations beyond the cloud's mean distance at which a point goes")
      ->check(kPositive)
      ->capture_default_str();
}

// run's options as CLI11 fills them: --method is a name, which CLI11 checks and run_args()
// makes a vkdps::Method.
struct RunCommand {
  RunArgs args;
  std::string method = "dpsnet";
  CLI::Option* min_depth = nullptr;
};

RunArgs run_args(const RunCommand& command) {
  RunArgs a = command.args;
  a.method = vkdps::parse_method(command.method);
  a.min_depth_given = command.min_depth->count() > 0;
  return a;
}

// reconstruct's options as CLI11 fills them, completed by reconstruct_options() as run's by run_args().
struct ReconstructCommand {
  vkdps::recon::ReconstructOptions options;
  std::string method = "dpsnet", shard;
  CLI::Option* min_depth = nullptr;
};

vkdps::recon::ReconstructOptions reconstruct_options(const ReconstructCommand& command) {
  vkdps::recon::ReconstructOptions o = command.options;
  o.method = vkdps::parse_method(command.method);
  o.min_depth_given = command.min_depth->count() > 0;
  if (!command.shard.empty()) vkdps::cli::parse_shard(command.shard, "--shard", &o.shard_index, &o.shard_count);
  // The library reads --size with sscanf, which wraps a side beyond int: it gets the text
  // this parse accepted, written plainly.
  if (!o.size.empty()) {
    int width = 0, height = 0;
    vkdps::cli::parse_size(o.size, "--size", &width, &height);
    o.size = std::to_string(width) + "x" + std::to_string(height);
  }
  return o;
}

// Every subcommand's options, which CLI11 fills as it parses.
struct Commands {
  TuneArgs tune;
  ConvertArgs convert;
  MakeWeightsArgs make_weights;
  RunCommand run;
  ReconstructCommand reconstruct;
  FuseArgs fuse;
  EvalSceneArgs eval_scene;
  ScaleArgs scale;
  EvalArgs eval;
};

void add_tune(CLI::App& app, TuneArgs& a) {
  auto* tune = app.add_subcommand(
      "tune", "Time each conv kernel candidate on this device and keep the fastest for DPSNet runs (a few minutes)");
  tune->add_option("--size", a.size, "the image size WIDTHxHEIGHT whose feature maps are timed (default 320x240)");
  tune->add_option("--device", a.device, "device index or name substring (see vkdps devices)");
}

void add_convert(CLI::App& app, ConvertArgs& a) {
  auto* convert = app.add_subcommand("convert", "Convert the official DPSNet checkpoint to a vkdps weights file");
  convert->add_option("CHECKPOINT", a.checkpoint, "dpsnet.pth.tar (legacy or zip torch format)")
      ->check(kNonEmpty)
      ->required();
  convert->add_option("-o,--output", a.output, "output weights file")->check(kNonEmpty)->required();
  convert->add_flag("--fp16", a.fp16, "store weights as float16");
}

void add_make_weights(CLI::App& app, MakeWeightsArgs& a) {
  auto* make_weights = app.add_subcommand(
      "make-weights", "Write DPSNet weights with random values: useless for depth, for plumbing and benchmarks");
  make_weights->add_option("--random", a.output, "the weights file to write (random values)")
      ->check(kNonEmpty)
      ->required();
  make_weights->add_option("--seed", a.seed, "the random generator's seed (the same seed, the same file)")
      ->transform(integer_in(0, UINT32_MAX));
  make_weights->add_flag("--fp16", a.fp16, "store weights as float16");
}

void add_run(CLI::App& app, RunCommand& command) {
  RunArgs& a = command.args;
  auto* run = app.add_subcommand("run", "Estimate the reference view's depth for a scene");
  run->add_option("SCENE", a.scene, "DeMoN folder (cam.txt, poses.txt) or COLMAP text model (sparse/)")
      ->check(kNonEmpty)
      ->required();
  run->add_option("-o,--output", a.outdir, "output folder (created if needed)")->check(kNonEmpty)->required();
  run->add_option("--weights", a.weights, "DPSNet weights: a file from vkdps convert, or the checkpoint itself")
      ->check(kNonEmpty);
  run->add_option("--method", command.method,
                  "dpsnet (needs --weights), or without weights classic (plane sweep) or patchmatch (slanted planes)")
      ->check(CLI::IsMember({"dpsnet", "classic", "patchmatch"}));
  run->add_option("--ref", a.ref, "reference image name (default: the first view)")->check(kNonEmpty);
  run->add_option("--src", a.sources, "source image name (repeatable; default: all other views)")->check(kNonEmpty);
  run->add_option("--labels", a.labels, "number of depth labels (the released model used 64)")->transform(kLabels);
  command.min_depth = run->add_option("--min-depth", a.min_depth,
                                      "nearest-plane parameter in the scene's units (default: from a COLMAP model's "
                                      "sparse points seen by the reference, else 0.5 m as the released model)")
                          ->check(kMinDepth);
  run->add_option("--size", a.size, "resize every image to WIDTHxHEIGHT (intrinsics scaled to match)");
  run->add_option("--scale", a.scale,
                  "metres per unit of a COLMAP model's poses and points, or a file from vkdps scale -o: depth "
                  "comes out in metres (default: in the model's units)")
      ->transform(kScale);
  run->add_option("--device", a.device, "device index or name substring (see vkdps devices)");
  run->add_flag("--also-initial", a.also_initial, "also write the depth before cost aggregation (DPSNet)");
  run->add_flag("-q,--quiet", a.quiet, "no progress lines");
}

void add_reconstruct(CLI::App& app, ReconstructCommand& command) {
  vkdps::recon::ReconstructOptions& rec = command.options;
  auto* reconstruct =
      app.add_subcommand("reconstruct", "Depth for every view of a scene, neighbours chosen per view, then fused");
  reconstruct->add_option("SCENE", rec.scene, "DeMoN folder or COLMAP text model")->check(kNonEmpty)->required();
  reconstruct->add_option("-o,--output", rec.out, "output folder (created if needed; reruns skip complete views)")
      ->check(kNonEmpty)
      ->required();
  reconstruct->add_option("--weights", rec.weights, "DPSNet weights file (from vkdps convert)")->check(kNonEmpty);
  reconstruct
      ->add_option("--method", command.method,
                   "dpsnet (needs --weights), or without weights classic (plane sweep) or patchmatch (slanted "
                   "planes, a photometric and a geometric pass)")
      ->check(CLI::IsMember({"dpsnet", "classic", "patchmatch"}));
  reconstruct->add_option("--views", rec.views, "reconstruct only these images (names; default: every view)")
      ->check(kNonEmpty);
  reconstruct->add_option("--every", rec.every, "reconstruct every K-th view (scene order)")
      ->transform(integer_in(1, INT32_MAX));
  reconstruct
      ->add_option("--neighbours", rec.neighbours, "source views per depth map (default 2; patchmatch 8, at most 8)")
      ->transform(integer_in(1, 64));
  reconstruct->add_option("--pairs", rec.pairs_file, "MVSNet pair.txt with the neighbours to use (view indices)")
      ->check(kNonEmpty);
  reconstruct->add_option("--labels", rec.labels, "number of depth labels")->transform(kLabels);
  command.min_depth = reconstruct
                          ->add_option("--min-depth", rec.min_depth,
                                       "nearest-plane parameter in the scene's units (default: from a COLMAP "
                                       "model's sparse points, else 0.5 m)")
                          ->check(kMinDepth);
  reconstruct->add_option("--size", rec.size, "resize every image to WIDTHxHEIGHT");
  reconstruct
      ->add_option("--scale", rec.scale,
                   "metres per unit of a COLMAP model, or a file from vkdps scale -o (depth and cloud in metres)")
      ->transform(kScale);
  reconstruct->add_option("--shard", command.shard, "I/N: reconstruct the I-th of N deterministic subsets (1-based)");
  reconstruct->add_option("--device", rec.device, "device index or name substring");
  add_fusion_options(reconstruct, rec.fusion);
  reconstruct->add_flag("--no-feature-cache", rec.no_feature_cache,
                        "DPSNet and PatchMatch: prepare every image for every view that uses it (same result, slower)");
  reconstruct->add_flag("-q,--quiet", rec.quiet, "no progress lines");
}

void add_fuse(CLI::App& app, FuseArgs& a) {
  auto* fuse = app.add_subcommand("fuse", "Filter and fuse the depth maps of a reconstruction (after its shards)");
  fuse->add_option("OUT", a.dir, "the reconstruct output folder")->check(kNonEmpty)->required();
  add_fusion_options(fuse, a.options);
  fuse->add_flag("-q,--quiet", a.quiet, "no progress lines");
}

void add_eval_scene(CLI::App& app, EvalSceneArgs& a) {
  auto* eval_scene =
      app.add_subcommand("eval-scene", "Compare a reconstruction (depth maps, filter, fused cloud) with ground truth");
  eval_scene->add_option("OUT", a.out, "the reconstruct output folder")->check(kNonEmpty)->required();
  eval_scene->add_option("SCENE", a.scene, "the scene, with depth/NAME.png ground truth")->required()->check(kNonEmpty);
  eval_scene->add_option("--threshold", a.options.threshold, "distance for accuracy and completeness (m)")
      ->check(kPositive);
  eval_scene
      ->add_option("--error-maps", a.options.error_maps,
                   "write DIR/NAME.png per view: red too far, blue too near (full at 10%), dim where "
                   "the filter dropped the pixel, grey without ground truth")
      ->check(kNonEmpty);
  eval_scene
      ->add_option("--align", a.options.align,
                   "none; global: scale the reconstruction by the median over views of median(gt / depth) (a model "
                   "in its own units against metric ground truth); median: each view's depth by its own, the cloud "
                   "by the global one")
      ->check(CLI::IsMember({"none", "median", "global"}));
  eval_scene->add_flag("--json", a.json, "print JSON instead of a table");
}

void add_eval(CLI::App& app, EvalArgs& a) {
  auto* eval = app.add_subcommand("eval", "Compare a depth map with ground truth (DPSNet paper's metrics)");
  eval->add_option("PRED", a.pred, "predicted depth (.npy, .pfm or uint16 millimetre .png)")
      ->check(kNonEmpty)
      ->required();
  eval->add_option("GT", a.gt, "ground-truth depth (same formats; 0 = invalid)")->check(kNonEmpty)->required();
  eval->add_option("--min-depth", a.min_depth,
                   "smallest ground-truth depth scored (scene units; the DeMoN/DPSNet protocol's 0.5 m)")
      ->check(kNonNegative)
      ->capture_default_str();
  eval->add_option("--max-depth", a.max_depth,
                   "largest ground-truth depth scored; pixels beyond either are left out (the protocol's 10 m)")
      ->check(kPositive)
      ->capture_default_str();
  eval->add_option("--align", a.align,
                   "none, or median: first multiply the prediction by median(gt / pred), for depth in a model's units")
      ->check(CLI::IsMember({"none", "median"}));
  eval->add_flag("--json", a.json, "print JSON instead of a table");
}

void add_scale(CLI::App& app, ScaleArgs& a) {
  auto* scale = app.add_subcommand(
      "scale",
      "Find a COLMAP model's metres per unit, for --scale, from one known distance or reference camera centres");
  scale
      ->add_option("INPUT", a.input,
                   "a folder written by vkdps reconstruct (--distance needs its depth maps), or for --reference "
                   "also a scene")
      ->check(kNonEmpty)
      ->required();
  auto* distance = scale
                       ->add_option("--distance", a.distance,
                                    "two pixels of one reconstructed view (pixel centres at integers, in the "
                                    "scene's image) and the metres between them; each gets the median depth of "
                                    "the 5x5 pixels around it. A reconstruction made with --scale R is handled: "
                                    "the result is still the scene file's metres per unit")
                       ->expected(4)
                       ->type_name("VIEW U1,V1 U2,V2 METRES");
  scale
      ->add_option("--reference", a.reference,
                   "lines IMAGE_NAME X Y Z: camera centres in metres (GPS, a survey) of at least 3 images not on "
                   "one line; a similarity is fitted to the model's centres and its residuals printed")
      ->check(kNonEmpty)
      ->type_name("FILE")
      ->excludes(distance);
  scale->add_option("-o,--output", a.output, "also write the scale to this JSON file, which --scale FILE reads")
      ->check(kNonEmpty)
      ->type_name("FILE");
}

// In the order `vkdps --help` lists them.
void add_commands(CLI::App& app, Commands& commands) {
  app.add_subcommand("devices", "List Vulkan devices with index, type, memory and driver");
  add_tune(app, commands.tune);
  add_convert(app, commands.convert);
  add_make_weights(app, commands.make_weights);
  add_run(app, commands.run);
  add_reconstruct(app, commands.reconstruct);
  add_fuse(app, commands.fuse);
  add_eval_scene(app, commands.eval_scene);
  add_scale(app, commands.scale);
  add_eval(app, commands.eval);
}

int run_command(const CLI::App& app, const Commands& commands) {
  if (app.got_subcommand("devices")) return cmd_devices();
  if (app.got_subcommand("tune")) return cmd_tune(commands.tune);
  if (app.got_subcommand("convert")) return cmd_convert(commands.convert);
  if (app.got_subcommand("make-weights")) return cmd_make_random_weights(commands.make_weights);
  if (app.got_subcommand("run")) return cmd_run(run_args(commands.run));
  if (app.got_subcommand("eval")) return cmd_eval(commands.eval);
  if (app.got_subcommand("reconstruct")) return cmd_reconstruct(reconstruct_options(commands.reconstruct));
  if (app.got_subcommand("fuse")) return cmd_fuse(commands.fuse);
  if (app.got_subcommand("eval-scene")) return cmd_eval_scene(commands.eval_scene);
  if (app.got_subcommand("scale")) return cmd_scale(commands.scale);
  return 2;
}

// The command's exit code, its failure reported on standard error.
int run_reporting_failure(const CLI::App& app, const Commands& commands) {
  try {
    return run_command(app, commands);
  } catch (const vkdps::Error& e) {
    // The library's messages name no flags; the forwards' two size flags are the CLI's to suggest.
    const bool memory = e.code() == vkdps::ErrorCode::OutOfMemory || e.code() == vkdps::ErrorCode::LimitExceeded;
    const bool forward = app.got_subcommand("run") || app.got_subcommand("reconstruct");
    std::fprintf(stderr, "vkdps: %s%s\n", e.what(),
                 memory && forward ? " (a smaller --size WIDTHxHEIGHT or fewer --labels need less memory)" : "");
    return exit_code_for(e.code());
  } catch (const std::filesystem::filesystem_error& e) {
    // A folder that cannot be created or listed: the machine's file system, named.
    std::fprintf(stderr, "vkdps: %s: %s\n", e.path1().c_str(), e.code().message().c_str());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "vkdps: host memory exhausted\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdps: internal error: %s\n", e.what());
    return 1;
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"vkdps: DPSNet multi-view stereo on any Vulkan device"};
  app.require_subcommand(1);
  Commands commands;
  add_commands(app, commands);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  return finish_stdout(run_reporting_failure(app, commands));
}
