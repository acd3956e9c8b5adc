// `vkdps eval-scene OUT SCENE`: a reconstruction against the scene's
// ground-truth depth maps (SCENE/depth/STEM.png uint16 mm or .npy, else
// SCENE/STEM.npy, as the bundled samples have them).
//
//  * per view, the DPSNet paper's metrics of the unfiltered depth (io/metrics.hpp),
//    averaged over views;
//  * after filtering (OUT/masks): a1 and abs_rel over the kept pixels with
//    ground truth, and the share of ground-truth pixels kept;
//  * the fused cloud (OUT/fused.ply) against the ground-truth points (every
//    view's ground truth back-projected to the world, one point per
//    voxel_size voxel, the mean of those in it): accuracy = share of fused
//    points within `threshold` of a ground-truth point, completeness = share of
//    ground-truth points within `threshold` of a fused point, F-score their
//    harmonic mean;
//  * the kept pixels by ground-truth depth range: how many, the share within
//    `threshold` of the ground truth, and the median signed relative error
//    (p - g) / g, which shows a bias that the absolute metrics hide, and that
//    median per view;
//  * with error_maps, one PNG per view of that signed error (see evaluate_scene);
//  * where OUT/pairs.txt names each view's sources, the per-view abs_rel split
//    by how many of them see the pixel in the ground truth: its point projects
//    into the source onto ground truth within 1% of its depth there. Pixels
//    no source sees cannot be matched, only filled.
#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

namespace vkdps::recon {

struct SceneEvalOptions {
  double min_depth = 0.5, max_depth = 10;  // ground-truth range evaluated, as `vkdps eval`
  double threshold = 0.05;                 // metres
  double voxel_size = 0.01;                // metres
  std::string error_maps;                  // folder for the per-view error maps; "" writes none
  // For a reconstruction in a model's units against metric ground truth:
  // "none"; "global", every depth, pose translation and fused point scaled by
  // the median over the views of median(gt / depth); "median", each view's
  // depth metrics with its own median(gt / depth), the cloud with the global one.
  std::string align = "none";
};

struct DepthRangeEval {
  double min_depth = 0, max_depth = 0;  // ground truth in [min_depth, max_depth)
  size_t pixels = 0;                    // kept pixels with ground truth in the range
  double within_threshold = 0;          // share of them with |p - g| < threshold
  double median_relative_error = 0;     // median of (p - g) / g: > 0 is too far
};

struct SceneEval {
  double scale = 1;  // the global scale applied (SceneEvalOptions::align), else 1
  size_t views = 0;
  double mean_abs_rel = 0, mean_a1 = 0;  // unfiltered, mean over views
  double kept_a1 = 0, kept_abs_rel = 0;  // filtered, over all kept pixels with ground truth
  double kept_share = 0;                 // kept ground-truth pixels / ground-truth pixels
  size_t fused_points = 0, gt_points = 0;
  double accuracy = 0, completeness = 0, f_score = 0;
  std::vector<DepthRangeEval> kept_by_depth;  // the ranges of kDepthRangeEdges that hold kept pixels
  // Per view with kept pixels, in scene order: (name, median of (p - g) / g over them). A bias that
  // changes sign from view to view points at the poses rather than at the matcher.
  std::vector<std::pair<std::string, double>> view_median_relative_error;
  // Seen by none, one, or two or more of the view's sources; empty without
  // OUT/pairs.txt. Shares and contributions are means over views, so the
  // contributions add up to mean_abs_rel.
  struct Visibility {
    double share = 0;         // of the pixels evaluated
    double contribution = 0;  // to mean_abs_rel
    double abs_rel = 0;       // over these pixels of all views
  };
  std::vector<Visibility> by_visibility;
};

// Edges of the depth ranges of SceneEval::kept_by_depth, in metres (the last range is closed).
inline constexpr double kDepthRangeEdges[] = {0.5, 1, 1.5, 2, 3, 5, 10};

// Throws InvalidInput naming the file for a missing output or ground truth.
// With options.error_maps, writes there STEM.png for each view: red where the
// depth is too far, blue where too near, saturated at 10% relative error,
// full brightness where the filter kept the pixel and half where it dropped
// it; grey where there is no ground truth.
SceneEval evaluate_scene(const std::string& out, const std::string& scene, const SceneEvalOptions& options);

std::string scene_eval_json(const SceneEval& eval, const SceneEvalOptions& options);
std::string scene_eval_table(const SceneEval& eval, const SceneEvalOptions& options);

}  // namespace vkdps::recon
