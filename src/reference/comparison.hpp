// How the parity checks (tests and the benchmark) compare a result with its
// oracle. Every measure is +infinity when the two differ in size, are empty,
// or either holds a non-finite value, so a NaN or a missing element can never
// look like a small error (std::max(err, NaN) keeps err; nth_element over NaN
// is undefined).
#pragma once

#include <string>
#include <vector>

namespace vkdps::reference {

// max |actual - expected| / max |expected| (+inf when max |expected| is 0).
double relative_max_abs_error(const std::vector<float>& actual, const std::vector<float>& expected);

// Per-pixel |actual - expected| / expected for depth maps; +inf when an
// expected depth is not positive.
struct RelativeDepthError {
  double median = 0, max = 0;
};
RelativeDepthError relative_depth_error(const std::vector<float>& actual, const std::vector<float>& expected);

}  // namespace vkdps::reference
