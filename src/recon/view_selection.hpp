// Neighbour (source view) selection for every reference view of a scene.
//
// With COLMAP sparse points (sparse/points3D.txt with tracks), as COLMAP's
// and MVSNet's view selection do: a pair scores the sum, over the points both
// views see, of a Gaussian of the point's triangulation angle theta,
//   G(theta) = exp(-(theta - theta0)^2 / (2 sigma^2)), sigma = sigma1 below theta0 and sigma2 above,
// theta0 = 5 deg, sigma1 = 1 deg, sigma2 = 10 deg (MVSNet's colmap2mvsnet.py):
// too small an angle gives no depth resolution, a large one little overlap.
//
// Without points (DeMoN folders, sequences, an empty points3D.txt), and for a
// reference that shares no point with any view (its observations missing
// from the model): from the
// poses. Sample points fill the reference frustum (a pixel grid times depths
// spaced evenly in inverse depth over the swept range, as the labels are); a
// candidate is usable when its viewing direction is within
// max_view_angle_deg of the reference's and at least min_overlap of the
// samples project into its image in front of it; it scores the same G(theta)
// summed over those samples, divided by their count, with theta0 = 3 deg
// (pose_angle_deg): the samples are no surface, and a plane sweep's depth
// resolution comes from its labels more than from the angle: at the baselines
// of a sequence one label already shifts a pixel's match by about a pixel, so
// a wider angle adds little resolution and costs overlap and appearance change
// (views turned further from the reference); the smaller angle does better
// (README).
#pragma once

#include <string>
#include <optional>
#include <vector>

#include "vkdps/io/scene.hpp"
#include "recon/pairs.hpp"

namespace vkdps::recon {

struct ViewSelectionOptions {
  size_t candidates = 10;  // neighbours listed per view (MVSNet lists 10)
  // The swept depth range, for the pose-based frustum samples.
  double min_depth = 0.5, max_depth = 32;
  double max_view_angle_deg = 60;
  // theta0 of the angle weight G: with sparse points (MVSNet's), and from the poses.
  double points_angle_deg = 5, pose_angle_deg = 3;
  double min_overlap = 0.2;
  // Pairs scoring below this are not usable (a triangulation angle under
  // ~1 deg everywhere: the depth would be noise).
  double min_score = 1e-3;
  // Neighbours are picked greedily; a candidate whose baseline (from the
  // reference's centre) makes a cosine above this with an already picked
  // one's comes after all others: sources on all sides of the reference.
  double same_side_cosine = 0.5;
};

// The image size of every view, as the depth maps will have it (for the
// pose-based overlap; the intrinsics in `scene` are for `sizes` divided by
// `scale`, see select_neighbours).
struct ViewSize {
  int width = 0, height = 0;
  std::array<double, 9> K{};
};

// Each view's size and intrinsics at the depth maps' size (`width` x `height`,
// or its own when 0), from the image headers alone: nothing is decoded, so a
// scene whose images or --size cannot run is refused in seconds. Throws
// InvalidInput naming an image that is missing, not a JPEG or PNG, too large,
// or not of its camera's size.
std::vector<ViewSize> view_sizes(const io::Scene& scene, int width, int height);
// The same for one view.
ViewSize view_size(const io::SceneView& view, int width, int height);

// Sparse points of a COLMAP model: per point, the indices (into scene.views)
// of the images that see it, and its position. Empty when sparse/points3D.txt
// is absent or lists no point. Throws InvalidInput naming the file and line for
// a malformed line or an IMAGE_ID that images.txt does not list.
struct SparsePoint {
  std::array<double, 3> xyz{};
  std::vector<size_t> views;
};
std::vector<SparsePoint> read_sparse_points(const io::Scene& scene);

// The depths (along the optical axis, in the model's units) of the sparse
// points whose track lists `view`: their 2nd and 98th percentiles, as COLMAP's
// PatchMatch and MVSNet's data preparation bound a view's sweep by its
// points. std::nullopt with fewer than kMinRangePoints such points in front
// of the camera.
struct SparseDepthRange {
  double near = 0, far = 0;
  size_t points = 0;
};
inline constexpr size_t kMinRangePoints = 20;
std::optional<SparseDepthRange> sparse_depth_range(const io::Scene& scene, size_t view,
                                                   const std::vector<SparsePoint>& points);
// The same for a view that sees too few points itself, from the points its
// `neighbours` see that project into its image (of `size`) in front of it:
// their depths in its frame.
std::optional<SparseDepthRange> neighbour_depth_range(const io::Scene& scene, size_t view, const ViewSize& size,
                                                      const std::vector<size_t>& neighbours,
                                                      const std::vector<SparsePoint>& points);

// The nearest-plane parameter (DpsnetInput::min_depth) whose sweep of `labels`
// planes (labels * min_depth / (labels - 1) out to labels * min_depth, then
// infinity) starts a margin in front of range.near: the planes scale with the
// scene, so a model in any units gets the sweep a metric one would.
double min_depth_for(const SparseDepthRange& range, int labels);

// For each of `references` (indices into scene.views), its usable neighbours
// among all the scene's views, at most options.candidates, in the greedy
// order described at same_side_cosine (listed with their undiscounted scores). A
// reference with none gets an empty list (the caller skips it with a reason).
PairList select_neighbours(const io::Scene& scene, const std::vector<ViewSize>& sizes,
                           const std::vector<SparsePoint>& points, const std::vector<size_t>& references,
                           const ViewSelectionOptions& options);

}  // namespace vkdps::recon
