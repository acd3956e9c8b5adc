#include "recon/scene_eval.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unordered_map>

#include "util/bounded_file.hpp"
#include "util/atomic_file.hpp"
#include "util/paths.hpp"
#include "vkdps/io/depth_io.hpp"
#include "io/png.hpp"
#include "vkdps/io/image.hpp"
#include "io/metrics.hpp"
#include "vkdps/io/scene.hpp"
#include "net/dpsnet_input.hpp"
#include "recon/camera_matrices.hpp"
#include "recon/fusion.hpp"
#include "recon/pairs.hpp"
#include "recon/reconstruct.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void bad_input(const std::string& what) { throw Error(ErrorCode::InvalidInput, what); }

std::string ground_truth_path(const io::Scene& scene, const std::string& name) {
  const std::string stem = fs::path(name).replace_extension("").string();
  const fs::path root(scene.root);
  for (const fs::path& p : {root / "depth" / (stem + ".png"), root / "depth" / (stem + ".npy"), root / (stem + ".npy")})
    if (fs::is_regular_file(p)) return p.string();
  bad_input("no ground truth for " + name + " (looked for " + (root / "depth" / (stem + ".png")).string() + ", .npy)");
}

// A depth map (predicted or ground truth), refused by its size before it is read when it is
// larger than any float32 map of an image vkdps reads (io::kMaxImagePixels):
// a sparse file declaring a huge shape would otherwise be allocated whole.
DepthMap read_map_bounded(const fs::path& path) {
  constexpr uint64_t kMaxHeaderBytes = 64 << 10;
  const uint64_t bytes = regular_file_size(path.string());
  if (bytes > 4 * static_cast<uint64_t>(io::kMaxImagePixels) + kMaxHeaderBytes)
    bad_input(path.string() + ": " + std::to_string(bytes) + " bytes, more than a float32 map of " +
              std::to_string(io::kMaxImagePixels) + " pixels (the largest image) needs");
  return io::read_depth(path.string());
}

// Points hashed by the cell of side `cell` they fall in.
class Grid {
 public:
  explicit Grid(double cell) : cell_(cell) {}
  void add(const Eigen::Vector3f& p) { cells_[key(cell_of(p))].push_back(p); }
  // Is any stored point within r (<= cell) of p? The own cell is tried first.
  bool near(const Eigen::Vector3f& p, double r) const {
    const Eigen::Vector3i c = cell_of(p);
    const float r2 = static_cast<float>(r * r);
    auto test = [&](const Eigen::Vector3i& k) {
      auto it = cells_.find(key(k));
      if (it == cells_.end()) return false;
      for (const auto& q : it->second)
        if ((q - p).squaredNorm() <= r2) return true;
      return false;
    };
    if (test(c)) return true;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
          if ((dx || dy || dz) && test(c + Eigen::Vector3i(dx, dy, dz))) return true;
    return false;
  }

 private:
  Eigen::Vector3i cell_of(const Eigen::Vector3f& p) const {
    return {static_cast<int>(std::floor(p.x() / cell_)), static_cast<int>(std::floor(p.y() / cell_)),
            static_cast<int>(std::floor(p.z() / cell_))};
  }
  static uint64_t key(const Eigen::Vector3i& c) {
    return (static_cast<uint64_t>(c.x() & 0x1fffff) << 42) | (static_cast<uint64_t>(c.y() & 0x1fffff) << 21) |
           static_cast<uint64_t>(c.z() & 0x1fffff);
  }
  double cell_;
  std::unordered_map<uint64_t, std::vector<Eigen::Vector3f>> cells_;
};

struct Camera {
  Eigen::Matrix3d K, R;  // K for the image size asked for; world to camera
  Eigen::Vector3d t;
};

// The view's camera for an image of width x height, its translation scaled
// by `scale`. K is calibrated for the view's size, or where the scene does not
// say (DeMoN), for native_width x native_height (its ground truth's).
Camera camera_of(const io::SceneView& view, int native_width, int native_height, int width, int height, double scale) {
  const int calibrated_w = view.width > 0 ? view.width : native_width,
            calibrated_h = view.height > 0 ? view.height : native_height;
  const auto K = resized_intrinsics(view.K, calibrated_w, calibrated_h, width, height);
  return {intrinsics_of(K), rotation_of(view.pose), translation_of(view.pose) * scale};
}

// Per pixel of `gt` (a view's ground truth, for camera `camera`), how
// many of `sources` see its point: it projects into the source, onto ground
// truth within 1% of the point's depth there. Sources' ground truth in their
// own size, with their intrinsics scaled to it.
std::vector<uint8_t> seen_by(const io::Scene& scene, const DepthMap& gt, const Camera& camera,
                             const std::vector<size_t>& sources, double scale) {
  std::vector<uint8_t> seen(gt.values.size(), 0);
  const Eigen::Matrix3d K_inv = camera.K.inverse();
  for (size_t s : sources) {
    const io::SceneView& source = scene.views[s];
    const DepthMap sgt = read_map_bounded(ground_truth_path(scene, source.name));
    const Camera sc = camera_of(source, sgt.width, sgt.height, sgt.width, sgt.height, scale);
    // Reference camera to source pixels.
    const Eigen::Matrix3d A = sc.K * sc.R * camera.R.transpose();
    const Eigen::Vector3d b = sc.K * (sc.t - sc.R * camera.R.transpose() * camera.t);
    for (int y = 0; y < gt.height; ++y)
      for (int x = 0; x < gt.width; ++x) {
        const size_t i = static_cast<size_t>(y) * gt.width + x;
        const double d = gt.values[i];
        if (!(d > 0) || !std::isfinite(d)) continue;
        const Eigen::Vector3d c = A * (d * (K_inv * Eigen::Vector3d(x, y, 1))) + b;
        if (!(c.z() > 0)) continue;
        const long u = std::lround(c.x() / c.z()), v = std::lround(c.y() / c.z());
        if (u < 0 || v < 0 || u >= sgt.width || v >= sgt.height) continue;
        const double ds = sgt.values[static_cast<size_t>(v) * sgt.width + u];
        seen[i] += std::abs(ds - c.z()) <= 0.01 * c.z();
      }
  }
  return seen;
}

// The lower median for an even count (one of the values, as the tables show them).
double lower_median(std::vector<float>& values) {
  std::nth_element(values.begin(), values.begin() + (values.size() - 1) / 2, values.end());
  return values[(values.size() - 1) / 2];
}

// The scene's views are sorted into these groups by how many of their sources see a pixel.
constexpr int kVisibilityGroups = 3;  // seen by none, one, two or more
constexpr size_t kRanges = std::size(kDepthRangeEdges) - 1;

// The range of kDepthRangeEdges that holds `g`, kRanges outside every range; the last range is closed.
size_t depth_range_of(double g) {
  if (g < kDepthRangeEdges[0] || g > kDepthRangeEdges[kRanges]) return kRanges;
  const auto upper = std::upper_bound(std::begin(kDepthRangeEdges), std::end(kDepthRangeEdges), g);
  return std::min<size_t>(upper - std::begin(kDepthRangeEdges) - 1, kRanges - 1);
}

// The ground truth at the prediction's size (nearest neighbour).
DepthMap at_size_of(const DepthMap& pred, DepthMap gt) {
  if (gt.width == pred.width && gt.height == pred.height) return gt;
  cv::Mat g(gt.height, gt.width, CV_32F, gt.values.data()), resized;
  cv::resize(g, resized, cv::Size(pred.width, pred.height), 0, 0, cv::INTER_NEAREST);
  return DepthMap{pred.width, pred.height,
                  std::vector<float>(resized.ptr<float>(), resized.ptr<float>() + resized.total())};
}

fs::path depth_path_of(const fs::path& out, const io::SceneView& view) {
  return out / "depth" / (fs::path(view.name).replace_extension("").string() + ".npy");
}

// The ground-truth points, one per voxel: the mean of those in it.
struct Voxel {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int count = 0;
};
using Voxels = std::unordered_map<uint64_t, Voxel>;

uint64_t voxel_key(const Eigen::Vector3d& p, double voxel_size) {
  const auto c = [&](double v) {
    return static_cast<uint64_t>(static_cast<int64_t>(std::floor(v / voxel_size)) & 0x1fffff);
  };
  return (c(p.x()) << 42) | (c(p.y()) << 21) | c(p.z());
}

// Checks that OUT was reconstructed from `scene` where it records its scene,
// and puts the scene in the frame the reconstruction was made in. Returns the
// sources each view took (0 without a record).
int check_recorded_scene(const fs::path& out, const std::string& out_dir, const std::string& scene_dir,
                         io::Scene& scene) {
  // Depth maps are found by image name, which another scene may share: the
  // scene must be the one the reconstruction records.
  const fs::path manifest_path = out / "reconstruct.json";
  std::error_code absent;
  if (!fs::exists(manifest_path, absent)) return 0;
  const ReconstructionRecord record = read_reconstruction_record(manifest_path.string());
  std::error_code unresolved;
  if (fs::weakly_canonical(record.scene, unresolved) != fs::weakly_canonical(scene.root, unresolved)) {
    bad_input(out_dir + " was reconstructed from " + record.scene + " (" + manifest_path.string() + "), not from " +
              scene_dir + "; evaluate it against the scene it was made from");
  }
  if (record.scale > 0) io::rescale(scene, record.scale);
  return record.neighbours;
}

// Each view's first `neighbours` sources in OUT/pairs.txt, for the visibility
// breakdown; none without the file.
std::map<size_t, std::vector<size_t>> view_sources(const fs::path& out, const io::Scene& scene, int neighbours) {
  std::map<size_t, std::vector<size_t>> sources_of;
  const fs::path pairs_path = out / "pairs.txt";
  if (neighbours > 0 && fs::is_regular_file(pairs_path)) {
    for (const PairEntry& e : read_pairs(pairs_path.string(), scene.views.size()))
      for (size_t k = 0; k < e.neighbours.size() && static_cast<int>(k) < neighbours; ++k)
        sources_of[e.reference].push_back(e.neighbours[k].view);
  }
  return sources_of;
}

// Error maps are DIR/STEM.png: inside the scene they could replace its images
// or ground truth, in OUT's map folders (or a folder holding OUT) the
// reconstruction's own files. Refused before anything is written.
void check_error_map_folder(const std::string& folder, const std::string& out_dir, const std::string& scene_dir) {
  check_output_directory(folder);
  check_output_apart(folder, "--error-maps", scene_dir, "the scene", false);
  check_output_apart(out_dir, "the reconstruction", folder, "--error-maps", false);
  for (const char* maps : {"depth", "confidence", "normal", "patchmatch", "masks", "colmap"})
    check_output_apart(folder, "--error-maps", (fs::path(out_dir) / maps).string(), "the reconstruction's folder",
                       false);
}

void create_error_map_folder(const std::string& folder) {
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) throw Error(ErrorCode::Io, folder + ": cannot create the folder (" + ec.message() + ")");
}

// The scales of SceneEvalOptions::align: each view's median(gt / depth), and
// the median over the views (1 for "none").
struct Alignment {
  double global = 1;
  std::map<std::string, double> of_view;
};

Alignment alignment(const fs::path& out, const std::string& out_dir, const io::Scene& scene,
                    const std::string& scene_dir, const SceneEvalOptions& options) {
  if (options.align != "none" && options.align != "median" && options.align != "global")
    throw Error(ErrorCode::InvalidArgument, "align must be none, median or global, not '" + options.align + "'");
  Alignment alignment;
  if (options.align == "none") return alignment;
  std::vector<double> scales;
  for (const auto& view : scene.views) {
    if (!fs::is_regular_file(depth_path_of(out, view))) continue;
    const DepthMap pred = read_map_bounded(depth_path_of(out, view));
    const DepthMap gt = at_size_of(pred, read_map_bounded(ground_truth_path(scene, view.name)));
    alignment.of_view[view.name] = io::median_ratio(pred, gt, options.min_depth, options.max_depth);
    scales.push_back(alignment.of_view[view.name]);
  }
  if (scales.empty()) bad_input(out_dir + ": no depth maps of scene " + scene_dir);
  std::nth_element(scales.begin(), scales.begin() + static_cast<std::ptrdiff_t>(scales.size() / 2), scales.end());
  alignment.global = scales[scales.size() / 2];
  return alignment;
}

// What the views add up to, for the scene's filtered metrics and cloud.
struct Totals {
  size_t gt_pixels = 0, kept_pixels = 0, kept_a1 = 0;
  double kept_abs_rel = 0;
  double group_error[kVisibilityGroups] = {}, group_pixels[kVisibilityGroups] = {};
  std::vector<float> relative_errors[kRanges];  // (p - g) / g of the kept pixels per depth range
  size_t within_threshold[kRanges] = {};
  Voxels voxels;  // of every view's ground truth
};

// Adds the ground truth's points in range (at its own size, in the world of
// the ground truth's units) to their voxels.
void add_ground_truth_points(const DepthMap& gt, const Camera& camera, const SceneEvalOptions& options,
                             Voxels& voxels) {
  const Eigen::Matrix3d K_inv = camera.K.inverse();
  for (int y = 0; y < gt.height; ++y)
    for (int x = 0; x < gt.width; ++x) {
      const double d = gt.values[static_cast<size_t>(y) * gt.width + x];
      if (!(d >= options.min_depth && d <= options.max_depth)) continue;
      const Eigen::Vector3d world = camera.R.transpose() * (d * (K_inv * Eigen::Vector3d(x, y, 1)) - camera.t);
      Voxel& v = voxels[voxel_key(world, options.voxel_size)];
      v.sum += world;
      ++v.count;
    }
}

// Adds a view's unfiltered abs_rel split by how many of its sources see each
// pixel: to the scene's shares and contributions (means over views), and to
// the groups' totals.
void add_visibility(const DepthMap& pred, const DepthMap& gt, const std::vector<uint8_t>& seen, size_t valid_pixels,
                    const SceneEvalOptions& options, std::vector<SceneEval::Visibility>& by_visibility,
                    Totals& totals) {
  double error[kVisibilityGroups] = {}, pixels[kVisibilityGroups] = {};
  for (size_t i = 0; i < gt.values.size(); ++i) {
    const double g = gt.values[i];
    if (!(std::isfinite(g) && g > 0 && g >= options.min_depth && g <= options.max_depth)) continue;
    const double p = std::isfinite(pred.values[i]) && pred.values[i] > 0 ? pred.values[i] : io::kInvalidPredictionDepth;
    const int group = std::min<int>(seen[i], kVisibilityGroups - 1);
    error[group] += std::abs(g - p) / g;
    ++pixels[group];
  }
  const double n = static_cast<double>(valid_pixels);
  for (int k = 0; k < kVisibilityGroups; ++k) {
    by_visibility[k].share += pixels[k] / n;
    by_visibility[k].contribution += error[k] / n;
    totals.group_error[k] += error[k];
    totals.group_pixels[k] += pixels[k];
  }
}

// OUT/masks/STEM.png, checked to be an 8-bit mask of the depth map's size.
cv::Mat read_mask(const fs::path& out, const std::string& stem, const DepthMap& pred) {
  const fs::path mask_path = out / "masks" / (stem + ".png");
  cv::Mat mask = cv::imread(mask_path.string(), cv::IMREAD_UNCHANGED);
  if (mask.empty() || mask.type() != CV_8UC1 || mask.cols != pred.width || mask.rows != pred.height)
    bad_input(mask_path.string() + ": missing or not an 8-bit mask of the depth map's size (run vkdps fuse)");
  return mask;
}

// The colour of a pixel with ground truth in the error map (evaluate_scene):
// red too far, blue too near, saturated at 10%; dimmed where the filter
// dropped it. A pixel without a depth (0, non-finite) counts as too near by
// the whole range.
cv::Vec3b error_colour(double p, double g, bool kept) {
  const double relative = std::isfinite(p) && p > 0 ? (p - g) / g : -1;
  const double level = std::clamp(relative / 0.1, -1.0, 1.0) * (kept ? 255 : 128);
  return cv::Vec3b(static_cast<uint8_t>(std::max(-level, 0.0)), 0, static_cast<uint8_t>(std::max(level, 0.0)));
}

// Adds a view's pixels with ground truth in range to the totals: all of them,
// and the filtered metrics of the kept ones. Paints `error_map` unless it is
// empty; returns (p - g) / g of the kept pixels.
std::vector<float> add_kept_pixels(const DepthMap& pred, const DepthMap& gt, const cv::Mat& mask,
                                   const SceneEvalOptions& options, cv::Mat& error_map, Totals& totals) {
  std::vector<float> view_errors;
  for (size_t i = 0; i < gt.values.size(); ++i) {
    const double g = gt.values[i];
    if (!(g >= options.min_depth && g <= options.max_depth)) continue;
    ++totals.gt_pixels;
    const double p = pred.values[i];
    if (!error_map.empty())
      error_map.at<cv::Vec3b>(static_cast<int>(i / pred.width), static_cast<int>(i % pred.width)) =
          error_colour(p, g, mask.data[i]);
    if (!mask.data[i]) continue;
    ++totals.kept_pixels;
    totals.kept_abs_rel += std::abs(g - p) / g;
    if (std::max(g / p, p / g) < 1.25) ++totals.kept_a1;
    view_errors.push_back(static_cast<float>((p - g) / g));
    const size_t r = depth_range_of(g);
    if (r < kRanges) {
      totals.relative_errors[r].push_back(static_cast<float>((p - g) / g));
      totals.within_threshold[r] += std::abs(p - g) < options.threshold;
    }
  }
  return view_errors;
}

// Evaluates a view with a depth map in OUT: adds its metrics to `eval` and
// `totals`, and writes its error map where options.error_maps says.
void evaluate_view(const io::Scene& scene, size_t view_index, const fs::path& out, const SceneEvalOptions& options,
                   double scale, const std::vector<size_t>& sources, SceneEval& eval, Totals& totals) {
  const io::SceneView& view = scene.views[view_index];
  const std::string stem = fs::path(view.name).replace_extension("").string();
  DepthMap pred = read_map_bounded(depth_path_of(out, view));
  for (float& d : pred.values) d = static_cast<float>(d * scale);
  DepthMap gt = read_map_bounded(ground_truth_path(scene, view.name));
  // Ground-truth points at the ground truth's own size; the camera at the
  // prediction's size for the visibility of its pixels.
  const Camera camera = camera_of(view, gt.width, gt.height, gt.width, gt.height, eval.scale);
  const Camera pred_camera = camera_of(view, gt.width, gt.height, pred.width, pred.height, eval.scale);
  add_ground_truth_points(gt, camera, options, totals.voxels);
  // The per-pixel metrics at the prediction's size.
  gt = at_size_of(pred, std::move(gt));
  const auto metrics = io::evaluate_depth(pred, gt, options.min_depth, options.max_depth);
  ++eval.views;
  eval.mean_abs_rel += metrics.abs_rel;
  eval.mean_a1 += metrics.a1;
  if (!eval.by_visibility.empty())
    add_visibility(pred, gt, seen_by(scene, gt, pred_camera, sources, eval.scale), metrics.valid_pixels, options,
                   eval.by_visibility, totals);
  const cv::Mat mask = read_mask(out, stem, pred);
  cv::Mat error_map;
  if (!options.error_maps.empty()) error_map = cv::Mat(pred.height, pred.width, CV_8UC3, cv::Scalar(80, 80, 80));
  std::vector<float> view_errors = add_kept_pixels(pred, gt, mask, options, error_map, totals);
  if (!view_errors.empty()) eval.view_median_relative_error.emplace_back(view.name, lower_median(view_errors));
  if (!error_map.empty()) io::write_png((fs::path(options.error_maps) / (stem + ".png")).string(), error_map);
}

// The means over views and the kept pixels' metrics, from the totals.
void finish_depth_metrics(Totals& totals, SceneEval& eval) {
  eval.mean_abs_rel /= eval.views;
  eval.mean_a1 /= eval.views;
  for (int k = 0; k < static_cast<int>(eval.by_visibility.size()); ++k) {
    SceneEval::Visibility& group = eval.by_visibility[k];
    group.share /= eval.views;
    group.contribution /= eval.views;
    group.abs_rel = totals.group_pixels[k] > 0 ? totals.group_error[k] / totals.group_pixels[k] : 0;
  }
  eval.kept_share = totals.gt_pixels ? static_cast<double>(totals.kept_pixels) / totals.gt_pixels : 0;
  eval.kept_a1 = totals.kept_pixels ? static_cast<double>(totals.kept_a1) / totals.kept_pixels : 0;
  eval.kept_abs_rel = totals.kept_pixels ? totals.kept_abs_rel / totals.kept_pixels : 0;
  for (size_t r = 0; r < kRanges; ++r) {
    auto& errors = totals.relative_errors[r];
    if (errors.empty()) continue;
    DepthRangeEval range;
    range.min_depth = kDepthRangeEdges[r];
    range.max_depth = kDepthRangeEdges[r + 1];
    range.pixels = errors.size();
    range.within_threshold = static_cast<double>(totals.within_threshold[r]) / errors.size();
    range.median_relative_error = lower_median(errors);
    eval.kept_by_depth.push_back(range);
  }
}

// The fused cloud (scaled by eval.scale) against the ground-truth points.
void evaluate_cloud(const fs::path& out, const Voxels& voxels, const SceneEvalOptions& options, SceneEval& eval) {
  std::vector<FusedPoint> fused = read_fused_ply((out / "fused.ply").string());
  for (FusedPoint& p : fused) {
    p.x = static_cast<float>(p.x * eval.scale);
    p.y = static_cast<float>(p.y * eval.scale);
    p.z = static_cast<float>(p.z * eval.scale);
  }
  Grid gt_grid(options.threshold), fused_grid(options.threshold);
  std::vector<Eigen::Vector3f> gt_points;
  for (const auto& [key, v] : voxels) gt_points.push_back((v.sum / v.count).cast<float>());
  for (const auto& p : gt_points) gt_grid.add(p);
  for (const auto& p : fused) fused_grid.add({p.x, p.y, p.z});
  size_t accurate = 0, covered = 0;
  for (const auto& p : fused) accurate += gt_grid.near({p.x, p.y, p.z}, options.threshold);
  for (const auto& p : gt_points) covered += fused_grid.near(p, options.threshold);
  eval.fused_points = fused.size();
  eval.gt_points = gt_points.size();
  eval.accuracy = fused.empty() ? 0 : static_cast<double>(accurate) / fused.size();
  eval.completeness = gt_points.empty() ? 0 : static_cast<double>(covered) / gt_points.size();
  eval.f_score = eval.accuracy + eval.completeness > 0
                     ? 2 * eval.accuracy * eval.completeness / (eval.accuracy + eval.completeness)
                     : 0;
}

}  // namespace

SceneEval evaluate_scene(const std::string& out_dir, const std::string& scene_dir, const SceneEvalOptions& options) {
  const fs::path out(out_dir);
  if (!options.error_maps.empty()) check_error_map_folder(options.error_maps, out_dir, scene_dir);
  io::Scene scene = io::load_scene(scene_dir);
  const int neighbours = check_recorded_scene(out, out_dir, scene_dir, scene);
  const std::map<size_t, std::vector<size_t>> sources_of = view_sources(out, scene, neighbours);
  if (!options.error_maps.empty()) create_error_map_folder(options.error_maps);
  const Alignment scales = alignment(out, out_dir, scene, scene_dir, options);
  SceneEval eval;
  eval.scale = scales.global;
  eval.by_visibility.resize(sources_of.empty() ? 0 : kVisibilityGroups);
  Totals totals;
  const std::vector<size_t> no_sources;
  for (size_t v = 0; v < scene.views.size(); ++v) {
    if (!fs::is_regular_file(depth_path_of(out, scene.views[v]))) continue;
    const double scale = options.align == "median" ? scales.of_view.at(scene.views[v].name) : eval.scale;
    const auto sources = sources_of.find(v);
    evaluate_view(scene, v, out, options, scale, sources == sources_of.end() ? no_sources : sources->second, eval,
                  totals);
  }
  if (eval.views == 0) bad_input(out_dir + ": no depth maps of scene " + scene_dir);
  finish_depth_metrics(totals, eval);
  evaluate_cloud(out, totals.voxels, options, eval);
  return eval;
}

std::string scene_eval_json(const SceneEval& e, const SceneEvalOptions& o) {
  nlohmann::ordered_json json = {{"views", e.views},
                                 {"scale", e.scale},
                                 {"mean_abs_rel", e.mean_abs_rel},
                                 {"mean_a1", e.mean_a1},
                                 {"kept_a1", e.kept_a1},
                                 {"kept_abs_rel", e.kept_abs_rel},
                                 {"kept_share", e.kept_share},
                                 {"fused_points", e.fused_points},
                                 {"gt_points", e.gt_points},
                                 {"threshold", o.threshold},
                                 {"accuracy", e.accuracy},
                                 {"completeness", e.completeness},
                                 {"f_score", e.f_score},
                                 {"kept_by_depth", nlohmann::ordered_json::array()}};
  for (const auto& r : e.kept_by_depth)
    json["kept_by_depth"].push_back({{"min_depth", r.min_depth},
                                     {"max_depth", r.max_depth},
                                     {"pixels", r.pixels},
                                     {"within_threshold", r.within_threshold},
                                     {"median_relative_error", r.median_relative_error}});
  if (!e.by_visibility.empty()) {
    json["by_visibility"] = nlohmann::ordered_json::array();
    const char* seen_by[] = {"none", "one", "two or more"};
    for (size_t k = 0; k < e.by_visibility.size(); ++k)
      json["by_visibility"].push_back({{"seen_by", seen_by[k]},
                                       {"share", e.by_visibility[k].share},
                                       {"contribution", e.by_visibility[k].contribution},
                                       {"abs_rel", e.by_visibility[k].abs_rel}});
  }
  json["view_median_relative_error"] = nlohmann::ordered_json::object();
  for (const auto& [name, median] : e.view_median_relative_error) json["view_median_relative_error"][name] = median;
  return json.dump(2);
}

std::string scene_eval_table(const SceneEval& e, const SceneEvalOptions& o) {
  char text[1024];
  std::snprintf(text, sizeof text,
                "views evaluated          %zu\n"
                "mean abs_rel (per view)  %.4f\n"
                "mean a1 (per view)       %.4f\n"
                "kept a1 (filtered)       %.4f\n"
                "kept abs_rel (filtered)  %.4f\n"
                "kept share of GT pixels  %.4f\n"
                "fused points             %zu\n"
                "GT points (%.0f cm voxels) %zu\n"
                "accuracy @ %.0f cm        %.4f\n"
                "completeness @ %.0f cm    %.4f\n"
                "F-score @ %.0f cm         %.4f",
                e.views, e.mean_abs_rel, e.mean_a1, e.kept_a1, e.kept_abs_rel, e.kept_share, e.fused_points,
                o.voxel_size * 100, e.gt_points, o.threshold * 100, e.accuracy, o.threshold * 100, e.completeness,
                o.threshold * 100, e.f_score);
  std::string table = text;
  table += "\nkept pixels by ground-truth depth:\n  depth m     pixels   within " +
           std::to_string(static_cast<int>(std::lround(o.threshold * 100))) + " cm   median (p - g) / g";
  for (const auto& r : e.kept_by_depth) {
    std::snprintf(text, sizeof text, "\n  %4.1f-%-4.1f %9zu   %12.4f   %+18.4f", r.min_depth, r.max_depth, r.pixels,
                  r.within_threshold, r.median_relative_error);
    table += text;
  }
  if (!e.view_median_relative_error.empty()) {
    std::vector<double> medians;
    for (const auto& [name, median] : e.view_median_relative_error) medians.push_back(median);
    std::sort(medians.begin(), medians.end());
    auto at = [&](double q) { return medians[static_cast<size_t>(q * (medians.size() - 1) + 0.5)]; };
    const auto above = std::count_if(medians.begin(), medians.end(), [](double m) { return m > 0.02; });
    const auto below = std::count_if(medians.begin(), medians.end(), [](double m) { return m < -0.02; });
    std::snprintf(text, sizeof text,
                  "\nper-view median (p - g) / g of the kept pixels: min %+.4f, 10%% %+.4f, 50%% %+.4f, 90%% %+.4f, "
                  "max %+.4f; %td views above +0.02, %td below -0.02",
                  medians.front(), at(0.1), at(0.5), at(0.9), medians.back(), above, below);
    table += text;
  }
  if (!e.by_visibility.empty()) {
    table += "\nper-view abs_rel by the view's sources that see the pixel (ground truth):";
    const char* seen_by[] = {"none", "one", "two or more"};
    for (size_t k = 0; k < e.by_visibility.size(); ++k) {
      const auto& v = e.by_visibility[k];
      std::snprintf(text, sizeof text, "\n  %-12s %6.2f%% of the pixels, %.4f of the mean (their abs_rel %.4f)",
                    seen_by[k], 100 * v.share, v.contribution, v.abs_rel);
      table += text;
    }
  }
  if (e.scale != 1) {
    std::snprintf(text, sizeof text, "\nthe reconstruction was scaled by %.6g first (--align)", e.scale);
    table += text;
  }
  return table;
}

}  // namespace vkdps::recon
