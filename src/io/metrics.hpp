// Depth accuracy metrics as DPSNet (and DeMoN before it) report them.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "vkdps/io/depth_io.hpp"

namespace vkdps::io {

// The depth, in metres, that stands in for an invalid prediction (0, negative
// or non-finite) at a pixel with valid ground truth. Leaving such pixels out
// would let a method score better by giving up on hard pixels; a near-zero
// stand-in instead fails every a1..a3 threshold and costs about the worst an
// underestimate can cost in every error mean (|gt - pred| / gt ~ 1, a huge
// log error). DepthMetrics::invalid_predictions says how many there were.
inline constexpr double kInvalidPredictionDepth = 1e-3;

struct DepthMetrics {
  double abs_rel = 0;              // mean |gt - pred| / gt
  double abs_diff = 0;             // mean |gt - pred|, metres
  double sq_rel = 0;               // mean (gt - pred)^2 / gt, metres
  double rmse = 0;                 // sqrt(mean (gt - pred)^2), metres
  double rmse_log = 0;             // sqrt(mean (ln gt - ln pred)^2)
  double a1 = 0;                   // share of pixels with max(gt / pred, pred / gt) < 1.25
  double a2 = 0;                   // ... < 1.25^2
  double a3 = 0;                   // ... < 1.25^3
  size_t valid_pixels = 0;         // pixels evaluated: finite gt > 0 with min_depth <= gt <= max_depth
  size_t invalid_predictions = 0;  // of those, pixels whose prediction was invalid
  double scale = 1;                // what the prediction was multiplied by first (median_ratio), else 1
  // The ground-truth depth range scored (the protocol's; the JSON and the table print it).
  double min_depth = 0, max_depth = 0;
};

// Evaluates `pred` against `gt` over the pixels counted in valid_pixels (the
// paper's protocol). Throws InvalidArgument for maps of different sizes, a
// range other than 0 <= min_depth <= max_depth (max_depth may be infinite) or
// no pixel to evaluate.
DepthMetrics evaluate_depth(const DepthMap& pred, const DepthMap& gt, double min_depth, double max_depth);

// Checks a forward's depth against its sweep (`labels` planes from
// labels * min_depth / (labels - 1) to labels * min_depth, then infinity).
// Throws InvalidInput when a pixel's depth is NaN: something in the forward
// was not finite (weights far out of range, say), which masking the pixel
// would hide. Returns warnings for maps that are finite but implausible:
// every valid pixel at one depth (the weights are not a trained network's),
// or more than half of them on the nearest or farthest plane (the depth
// range is probably wrong).
std::vector<std::string> check_sweep_depth(const DepthMap& depth, int labels, double min_depth);

// The median of gt / pred over the pixels where both are valid (gt within
// [min_depth, max_depth]): the factor that aligns the scale of a prediction in
// a model's units to the ground truth's, as the DeMoN and DPSNet evaluations
// align scale-ambiguous methods. Throws InvalidArgument when no pixel has both.
double median_ratio(const DepthMap& pred, const DepthMap& gt, double min_depth, double max_depth);

// The protocol's ground-truth range (DeMoN's and DPSNet's evaluations): `vkdps eval` and
// Python's vkdps.evaluate() score ground truth within it unless told otherwise.
inline constexpr double kEvaluatedMinDepth = 0.5, kEvaluatedMaxDepth = 10.0;

// evaluate_depth, after multiplying `pred` by median_ratio when `align_median` (a
// prediction in a model's units against metric ground truth); metrics.scale says by what.
// The one evaluation of `vkdps eval` and vkdps.evaluate(). Throws InvalidArgument for
// min_depth >= max_depth and as evaluate_depth does.
DepthMetrics evaluate_prediction(DepthMap pred, const DepthMap& gt, double min_depth, double max_depth,
                                 bool align_median);

// A JSON object with the fields of DepthMetrics, in declaration order.
std::string metrics_json(const DepthMetrics& metrics);

// An aligned table for people, one metric a line with what it measures.
std::string metrics_table(const DepthMetrics& metrics);

}  // namespace vkdps::io
