#include "reference/comparison.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace vkdps::reference {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();

bool comparable(const std::vector<float>& actual, const std::vector<float>& expected) {
  if (actual.size() != expected.size() || actual.empty()) return false;
  for (size_t i = 0; i < actual.size(); ++i)
    if (!std::isfinite(actual[i]) || !std::isfinite(expected[i])) return false;
  return true;
}

}  // namespace

double relative_max_abs_error(const std::vector<float>& actual, const std::vector<float>& expected) {
  if (!comparable(actual, expected)) return kInfinity;
  double err = 0, ref = 0;
  for (size_t i = 0; i < actual.size(); ++i) {
    err = std::max(err, std::fabs(static_cast<double>(actual[i]) - expected[i]));
    ref = std::max(ref, std::fabs(static_cast<double>(expected[i])));
  }
  return ref > 0 ? err / ref : (err == 0 ? 0 : kInfinity);
}

RelativeDepthError relative_depth_error(const std::vector<float>& actual, const std::vector<float>& expected) {
  if (!comparable(actual, expected)) return {kInfinity, kInfinity};
  std::vector<double> rel(actual.size());
  for (size_t i = 0; i < actual.size(); ++i) {
    if (!(expected[i] > 0)) return {kInfinity, kInfinity};
    rel[i] = std::fabs(static_cast<double>(actual[i]) - expected[i]) / expected[i];
  }
  RelativeDepthError e;
  e.max = *std::max_element(rel.begin(), rel.end());
  std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
  e.median = rel[rel.size() / 2];
  return e;
}

}  // namespace vkdps::reference
