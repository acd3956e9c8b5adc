#include "recon/view_selection.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <map>
#include <string_view>

#include "vkdps/io/image.hpp"
#include "net/dpsnet_input.hpp"
#include "recon/camera_matrices.hpp"
#include "util/text.hpp"
#include "util/text_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

constexpr double kSigma1 = 1.0, kSigma2 = 10.0;            // degrees, MVSNet's view selection
constexpr int kGridX = 12, kGridY = 9, kDepthSamples = 8;  // pose-based frustum samples
// A track line lists each image that sees the point: the caps hold the longest
// tracks and a model of millions of points, in bounded memory.
constexpr TextLimits kPointsText{size_t{4} << 20, uint64_t{1} << 30};
// The largest coordinate of a sparse point (after --scale): a billion units,
// far beyond any scene's extent, while a point farther than that would set a
// sweep whose planes (up to labels times the nearest depth) leave a float's
// range, and every view would then find no usable neighbour.
constexpr double kMaxCoordinate = 1e9;

double angle_weight(double theta_deg, double theta0) {
  const double sigma = theta_deg <= theta0 ? kSigma1 : kSigma2;
  const double d = theta_deg - theta0;
  return std::exp(-d * d / (2 * sigma * sigma));
}

struct Camera {
  Eigen::Matrix3d R, K;
  Eigen::Vector3d t, centre, axis;
  int width, height;
};

Camera camera_of(const io::SceneView& view, const ViewSize& size) {
  Camera c;
  c.R = rotation_of(view.pose);
  c.K = intrinsics_of(size.K);
  c.t = translation_of(view.pose);
  c.centre = -c.R.transpose() * c.t;
  c.axis = c.R.row(2).transpose();
  c.width = size.width;
  c.height = size.height;
  return c;
}

// The depth of `world` in camera c where it projects into c's image in front of it, else 0.
double depth_in_image(const Camera& c, const Eigen::Vector3d& world) {
  const Eigen::Vector3d in_camera = c.R * world + c.t;
  if (!(in_camera.z() > 0)) return 0;
  const Eigen::Vector3d p = c.K * in_camera;
  const double u = p.x() / p.z(), v = p.y() / p.z();
  return u >= -0.5 && u < c.width - 0.5 && v >= -0.5 && v < c.height - 0.5 ? in_camera.z() : 0;
}

double degrees_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double cosine = std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0);
  return std::acos(cosine) * 180.0 / M_PI;
}

// The score of `source` for `reference` from the poses, 0 when not usable.
double pose_score(const Camera& ref, const Camera& src, const ViewSelectionOptions& options) {
  if (degrees_between(ref.axis, src.axis) > options.max_view_angle_deg) return 0;
  if ((ref.centre - src.centre).norm() < 1e-9) return 0;
  const Eigen::Matrix3d K_inv = ref.K.inverse();
  int inside = 0, total = 0;
  double sum = 0;
  for (int d = 0; d < kDepthSamples; ++d) {
    const double inv_near = 1 / options.min_depth, inv_far = 1 / options.max_depth;
    const double depth = 1 / (inv_near + (inv_far - inv_near) * (d + 0.5) / kDepthSamples);
    for (int gy = 0; gy < kGridY; ++gy)
      for (int gx = 0; gx < kGridX; ++gx) {
        ++total;
        const Eigen::Vector3d pixel((gx + 0.5) * ref.width / kGridX - 0.5, (gy + 0.5) * ref.height / kGridY - 0.5, 1);
        const Eigen::Vector3d world = ref.R.transpose() * (depth * (K_inv * pixel) - ref.t);
        if (!(depth_in_image(src, world) > 0)) continue;
        ++inside;
        sum += angle_weight(degrees_between(ref.centre - world, src.centre - world), options.pose_angle_deg);
      }
  }
  if (inside < options.min_overlap * total) return 0;
  return sum / total;
}

}  // namespace

ViewSize view_size(const io::SceneView& view, int width, int height) {
  const io::ImageSize own = io::read_image_size(view.image_path);
  io::check_image_size(view, own.width, own.height);
  if (width > 0 && (own.width != width || own.height != height))
    return {width, height, resized_intrinsics(view.K, own.width, own.height, width, height)};
  return {own.width, own.height, view.K};
}

std::vector<ViewSize> view_sizes(const io::Scene& scene, int width, int height) {
  std::vector<ViewSize> sizes;
  for (const io::SceneView& v : scene.views) sizes.push_back(view_size(v, width, height));
  return sizes;
}

std::vector<SparsePoint> read_sparse_points(const io::Scene& scene) {
  const std::filesystem::path path = std::filesystem::path(scene.root) / "sparse" / "points3D.txt";
  std::vector<SparsePoint> points;
  std::error_code absent;
  if (scene.format != "colmap" || !std::filesystem::exists(path, absent)) return points;
  std::map<uint64_t, size_t> index_of;
  for (size_t i = 0; i < scene.views.size(); ++i) index_of[scene.views[i].colmap_id] = i;
  TextFile file(path.string(), kPointsText, "a points3D.txt");
  std::string line;
  while (file.next(line)) {
    const std::vector<std::string_view> tokens = split_fields(line);
    if (tokens.empty() || tokens[0].front() == '#') continue;
    if (tokens.size() < 8 || (tokens.size() - 8) % 2 != 0)
      file.error("expected POINT3D_ID X Y Z R G B ERROR then IMAGE_ID POINT2D_IDX pairs, found " +
                 std::to_string(tokens.size()) + " fields");
    SparsePoint point;
    for (int k = 0; k < 3; ++k) {
      const std::string_view text = tokens[1 + k];
      const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), point.xyz[k]);
      if (status != std::errc() || end != text.data() + text.size() || !std::isfinite(point.xyz[k]))
        file.error("coordinate '" + printable(text, 40) + "' is not a finite number");
      point.xyz[k] *= scene.metres_per_unit;  // as the scene's translations (io::rescale)
      if (!(std::abs(point.xyz[k]) <= kMaxCoordinate))
        file.error("coordinate '" + printable(text, 40) + "' is beyond 1e9" +
                   " (the sweep's depth planes would not be finite)");
    }
    for (size_t k = 8; k < tokens.size(); k += 2) {
      uint64_t id = 0;
      const std::string_view text = tokens[k];
      const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), id);
      if (status != std::errc() || end != text.data() + text.size())
        file.error("IMAGE_ID '" + printable(text, 40) + "' is not a non-negative integer");
      const auto it = index_of.find(id);
      if (it == index_of.end()) file.error("IMAGE_ID " + std::string(text) + " is not in images.txt");
      if (std::find(point.views.begin(), point.views.end(), it->second) == point.views.end())
        point.views.push_back(it->second);
    }
    if (point.views.size() >= 2) points.push_back(std::move(point));
  }
  return points;
}

namespace {

std::optional<SparseDepthRange> percentile_range(std::vector<double> depths) {
  if (depths.size() < kMinRangePoints) return std::nullopt;
  std::sort(depths.begin(), depths.end());
  const auto at = [&](double q) { return depths[static_cast<size_t>(q * (depths.size() - 1) + 0.5)]; };
  return SparseDepthRange{at(0.02), at(0.98), depths.size()};
}

bool sees(const SparsePoint& point, size_t view) {
  return std::find(point.views.begin(), point.views.end(), view) != point.views.end();
}

}  // namespace

std::optional<SparseDepthRange> sparse_depth_range(const io::Scene& scene, size_t view,
                                                   const std::vector<SparsePoint>& points) {
  const io::SceneView& v = scene.views[view];
  std::vector<double> depths;
  for (const SparsePoint& point : points) {
    if (!sees(point, view)) continue;
    const double z = v.pose[8] * point.xyz[0] + v.pose[9] * point.xyz[1] + v.pose[10] * point.xyz[2] + v.pose[11];
    if (z > 0) depths.push_back(z);
  }
  return percentile_range(std::move(depths));
}

std::optional<SparseDepthRange> neighbour_depth_range(const io::Scene& scene, size_t view, const ViewSize& size,
                                                      const std::vector<size_t>& neighbours,
                                                      const std::vector<SparsePoint>& points) {
  const Camera camera = camera_of(scene.views[view], size);
  std::vector<double> depths;
  for (const SparsePoint& point : points) {
    if (std::none_of(neighbours.begin(), neighbours.end(), [&](size_t n) { return sees(point, n); })) continue;
    const double z = depth_in_image(camera, Eigen::Vector3d(point.xyz[0], point.xyz[1], point.xyz[2]));
    if (z > 0) depths.push_back(z);
  }
  return percentile_range(std::move(depths));
}

double min_depth_for(const SparseDepthRange& range, int labels) {
  // The nearest plane at 80% of the 2nd percentile: surfaces a little nearer
  // than any triangulated point still fall inside the sweep.
  constexpr double kNearMargin = 0.8;
  return kNearMargin * range.near * (labels - 1) / labels;
}

namespace {

// Scores for every (reference, candidate) pair from the sparse points they
// both see, a row per reference.
std::vector<std::vector<double>> point_scores(const std::vector<Camera>& cameras,
                                              const std::vector<SparsePoint>& points,
                                              const std::vector<size_t>& references,
                                              const ViewSelectionOptions& options) {
  std::map<size_t, size_t> row_of;  // reference view -> its row
  for (size_t e = 0; e < references.size(); ++e) row_of[references[e]] = e;
  std::vector<std::vector<double>> scores(references.size(), std::vector<double>(cameras.size(), 0.0));
  for (const auto& point : points) {
    const Eigen::Vector3d x(point.xyz[0], point.xyz[1], point.xyz[2]);
    for (size_t a : point.views) {
      const auto it = row_of.find(a);
      if (it == row_of.end()) continue;
      for (size_t b : point.views) {
        if (b == a) continue;
        const double theta = degrees_between(cameras[a].centre - x, cameras[b].centre - x);
        scores[it->second][b] += angle_weight(theta, options.points_angle_deg);
      }
    }
  }
  return scores;
}

// Greedy, with sides: a candidate whose baseline points within 60 degrees of
// an already chosen one's waits until no other is left, so that the sources
// surround the reference (what one view cannot see for occlusion, one on the
// other side usually can); among equals, the best score first. `usable` is in
// index order: ties keep the lower index, so the choice is deterministic.
std::vector<Neighbour> surrounding_neighbours(const std::vector<Camera>& cameras, size_t reference,
                                              std::vector<Neighbour> usable, const ViewSelectionOptions& options) {
  std::vector<Neighbour> list;
  std::vector<Eigen::Vector3d> chosen_directions;
  auto same_side = [&](const Neighbour& c) {
    const Eigen::Vector3d direction = (cameras[c.view].centre - cameras[reference].centre).normalized();
    for (const auto& d : chosen_directions)
      if (direction.dot(d) > options.same_side_cosine) return true;
    return false;
  };
  while (!usable.empty() && list.size() < options.candidates) {
    size_t best = 0;
    bool best_same_side = same_side(usable[0]);
    for (size_t k = 1; k < usable.size(); ++k) {
      const bool k_same_side = same_side(usable[k]);
      if (k_same_side < best_same_side || (k_same_side == best_same_side && usable[k].score > usable[best].score)) {
        best = k;
        best_same_side = k_same_side;
      }
    }
    chosen_directions.push_back((cameras[usable[best].view].centre - cameras[reference].centre).normalized());
    list.push_back(usable[best]);
    usable.erase(usable.begin() + static_cast<std::ptrdiff_t>(best));
  }
  return list;
}

}  // namespace

PairList select_neighbours(const io::Scene& scene, const std::vector<ViewSize>& sizes,
                           const std::vector<SparsePoint>& points, const std::vector<size_t>& references,
                           const ViewSelectionOptions& options) {
  const size_t n = scene.views.size();
  std::vector<Camera> cameras;
  for (size_t i = 0; i < n; ++i) cameras.push_back(camera_of(scene.views[i], sizes[i]));
  std::vector<std::vector<double>> scores = point_scores(cameras, points, references, options);
  // From the poses without points, and for a reference that shares none with any view.
  for (size_t e = 0; e < references.size(); ++e)
    if (std::none_of(scores[e].begin(), scores[e].end(), [&](double v) { return v >= options.min_score; }))
      for (size_t s = 0; s < n; ++s)
        if (s != references[e]) scores[e][s] = pose_score(cameras[references[e]], cameras[s], options);
  PairList pairs;
  for (size_t e = 0; e < references.size(); ++e) {
    const size_t r = references[e];
    std::vector<Neighbour> usable;
    for (size_t s = 0; s < n; ++s)
      if (s != r && scores[e][s] >= options.min_score) usable.push_back({s, scores[e][s]});
    pairs.push_back({r, surrounding_neighbours(cameras, r, std::move(usable), options)});
  }
  return pairs;
}

}  // namespace vkdps::recon
