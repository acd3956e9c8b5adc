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
//    harmonic mean.
#pragma once

#include <cstddef>
#include <string>

namespace vkdps::recon {

struct SceneEvalOptions {
  double min_depth = 0.5, max_depth = 10;  // ground-truth range evaluated, as `vkdps eval`
  double threshold = 0.05;                 // metres
  double voxel_size = 0.01;                // metres
};

struct SceneEval {
  size_t views = 0;
  double mean_abs_rel = 0, mean_a1 = 0;  // unfiltered, mean over views
  double kept_a1 = 0, kept_abs_rel = 0;  // filtered, over all kept pixels with ground truth
  double kept_share = 0;                 // kept ground-truth pixels / ground-truth pixels
  size_t fused_points = 0, gt_points = 0;
  double accuracy = 0, completeness = 0, f_score = 0;
};

// Throws InvalidInput naming the file for a missing output or ground truth.
SceneEval evaluate_scene(const std::string& out, const std::string& scene, const SceneEvalOptions& options);

std::string scene_eval_json(const SceneEval& eval, const SceneEvalOptions& options);
std::string scene_eval_table(const SceneEval& eval, const SceneEvalOptions& options);

}  // namespace vkdps::recon
