#include "io/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "vkdps/error.hpp"

namespace vkdps::io {
namespace {

std::string describe(const DepthMap& depth) {
  return std::to_string(depth.width) + "x" + std::to_string(depth.height) + " (" + std::to_string(depth.values.size()) +
         " values)";
}

bool well_formed(const DepthMap& depth) {
  return depth.width > 0 && depth.height > 0 && depth.values.size() == size_t(depth.width) * size_t(depth.height);
}

}  // namespace

DepthMetrics evaluate_depth(const DepthMap& pred, const DepthMap& gt, double min_depth, double max_depth) {
  if (!well_formed(pred) || !well_formed(gt) || pred.width != gt.width || pred.height != gt.height) {
    throw Error(ErrorCode::InvalidArgument,
                "the prediction is " + describe(pred) + " but the ground truth is " + describe(gt));
  }
  if (!(min_depth >= 0 && max_depth >= min_depth)) {
    throw Error(ErrorCode::InvalidArgument, "the evaluation range needs 0 <= min_depth <= max_depth, got " +
                                                std::to_string(min_depth) + " and " + std::to_string(max_depth));
  }
  double abs_rel = 0, abs_diff = 0, sq_rel = 0, sq = 0, sq_log = 0;
  size_t a1 = 0, a2 = 0, a3 = 0;
  DepthMetrics m;
  for (size_t i = 0; i < gt.values.size(); ++i) {
    const double g = gt.values[i];
    if (!(std::isfinite(g) && g > 0 && g >= min_depth && g <= max_depth)) continue;
    double p = pred.values[i];
    if (!(std::isfinite(p) && p > 0)) {
      p = kInvalidPredictionDepth;
      ++m.invalid_predictions;
    }
    ++m.valid_pixels;
    const double diff = g - p;
    abs_rel += std::abs(diff) / g;
    abs_diff += std::abs(diff);
    sq_rel += diff * diff / g;
    sq += diff * diff;
    const double log_diff = std::log(g) - std::log(p);
    sq_log += log_diff * log_diff;
    const double ratio = std::max(g / p, p / g);
    a1 += ratio < 1.25;
    a2 += ratio < 1.25 * 1.25;
    a3 += ratio < 1.25 * 1.25 * 1.25;
  }
  if (m.valid_pixels == 0) {
    throw Error(ErrorCode::InvalidArgument, "no ground-truth pixel is valid and within [" + std::to_string(min_depth) +
                                                ", " + std::to_string(max_depth) + "] m; nothing to evaluate");
  }
  const double n = static_cast<double>(m.valid_pixels);
  m.min_depth = min_depth;
  m.max_depth = max_depth;
  m.abs_rel = abs_rel / n;
  m.abs_diff = abs_diff / n;
  m.sq_rel = sq_rel / n;
  m.rmse = std::sqrt(sq / n);
  m.rmse_log = std::sqrt(sq_log / n);
  m.a1 = a1 / n;
  m.a2 = a2 / n;
  m.a3 = a3 / n;
  return m;
}

DepthMetrics evaluate_prediction(DepthMap pred, const DepthMap& gt, double min_depth, double max_depth,
                                 bool align_median) {
  if (!(min_depth < max_depth)) {
    char text[96];
    std::snprintf(text, sizeof text, "min_depth %g must be less than max_depth %g", min_depth, max_depth);
    throw Error(ErrorCode::InvalidArgument, text);
  }
  double scale = 1;
  if (align_median) {
    scale = median_ratio(pred, gt, min_depth, max_depth);
    for (float& value : pred.values) value = static_cast<float>(value * scale);
  }
  DepthMetrics metrics = evaluate_depth(pred, gt, min_depth, max_depth);
  metrics.scale = scale;
  return metrics;
}

double median_ratio(const DepthMap& pred, const DepthMap& gt, double min_depth, double max_depth) {
  std::vector<double> ratios;
  for (size_t i = 0; i < gt.values.size() && i < pred.values.size(); ++i) {
    const double g = gt.values[i], p = pred.values[i];
    if (std::isfinite(g) && g > 0 && g >= min_depth && g <= max_depth && std::isfinite(p) && p > 0) {
      ratios.push_back(g / p);
    }
  }
  if (ratios.empty()) throw Error(ErrorCode::InvalidArgument, "no pixel has both a valid prediction and ground truth");
  const auto middle = ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2);
  std::nth_element(ratios.begin(), middle, ratios.end());
  return *middle;
}

std::string metrics_json(const DepthMetrics& m) {
  const nlohmann::ordered_json json = {
      {"abs_rel", m.abs_rel},
      {"abs_diff", m.abs_diff},
      {"sq_rel", m.sq_rel},
      {"rmse", m.rmse},
      {"rmse_log", m.rmse_log},
      {"a1", m.a1},
      {"a2", m.a2},
      {"a3", m.a3},
      {"valid_pixels", m.valid_pixels},
      {"invalid_predictions", m.invalid_predictions},
      {"scale", m.scale},
      {"min_depth", m.min_depth},
      {"max_depth", m.max_depth},
  };
  return json.dump(2);
}

std::string metrics_table(const DepthMetrics& m) {
  const struct {
    const char* name;
    double value;
    const char* meaning;
  } rows[] = {
      {"abs_rel", m.abs_rel, "mean |gt - pred| / gt"},
      {"abs_diff", m.abs_diff, "mean |gt - pred| (m)"},
      {"sq_rel", m.sq_rel, "mean (gt - pred)^2 / gt (m)"},
      {"rmse", m.rmse, "sqrt(mean (gt - pred)^2) (m)"},
      {"rmse_log", m.rmse_log, "sqrt(mean (ln gt - ln pred)^2)"},
      {"a1", m.a1, "share with max(gt/pred, pred/gt) < 1.25"},
      {"a2", m.a2, "share with max(gt/pred, pred/gt) < 1.25^2"},
      {"a3", m.a3, "share with max(gt/pred, pred/gt) < 1.25^3"},
  };
  std::string table;
  char line[160];
  for (const auto& row : rows) {
    std::snprintf(line, sizeof line, "%-9s %10.6f  %s\n", row.name, row.value, row.meaning);
    table += line;
  }
  std::snprintf(line, sizeof line, "%-9s %10zu  ground-truth pixels evaluated, %zu without a valid prediction\n",
                "pixels", m.valid_pixels, m.invalid_predictions);
  table += line;
  char range[48];
  std::snprintf(range, sizeof range, "%g-%g", m.min_depth, m.max_depth);
  std::snprintf(line, sizeof line, "%-9s %10s  ground-truth depths scored; pixels outside are left out\n", "range",
                range);
  table += line;
  if (m.scale != 1) {
    std::snprintf(line, sizeof line, "%-9s %10.6g  the prediction was multiplied by this first (median gt/pred)\n",
                  "scale", m.scale);
    table += line;
  }
  return table;
}

std::vector<std::string> check_sweep_depth(const DepthMap& depth, int labels, double min_depth) {
  size_t nan = 0, valid = 0, nearest = 0, farthest = 0;
  float lowest = INFINITY, highest = -INFINITY;
  for (const float d : depth.values) {
    if (std::isnan(d)) {
      ++nan;
      continue;
    }
    if (!(d > 0) || !std::isfinite(d)) continue;
    ++valid;
    lowest = std::min(lowest, d);
    highest = std::max(highest, d);
    // The plane index in inverse depth: labels - 1 at the nearest plane, 1 at the farthest.
    const double index = labels * min_depth / d;
    nearest += index > labels - 1.5;
    farthest += index < 1.5;
  }
  if (nan > 0) {
    throw Error(ErrorCode::InvalidInput,
                "the forward gave NaN depth at " + std::to_string(nan) + " of " + std::to_string(depth.values.size()) +
                    " pixels: a value inside it was not finite (weights or input out of range)");
  }
  std::vector<std::string> warnings;
  if (valid > 1 && lowest == highest) {
    warnings.push_back("every valid pixel has the same depth (" + std::to_string(lowest) +
                       " m): the weights are probably not a trained DPSNet's");
  } else if (valid > 0 && 2 * std::max(nearest, farthest) > valid) {
    const bool near = nearest >= farthest;
    warnings.push_back(std::to_string(100 * std::max(nearest, farthest) / valid) + "% of the valid pixels lie on the " +
                       (near ? "nearest" : "farthest") + " plane: the depth range is probably wrong (try a " +
                       (near ? "smaller" : "larger") + " --min-depth)");
  }
  return warnings;
}

}  // namespace vkdps::io
