// The softmax / soft-argmin depth regression, with the bilinear upsampling of
// the cost volume fused in, that turns a cost volume into depth
// (depth_regression.comp).
#pragma once

#include "ops/op_context.hpp"
#include "vkdps/defaults.hpp"

namespace vkdps::ops {

struct DepthRegressionArgs {
  DeviceSpan cost;   // labels x in_h x in_w
  DeviceSpan depth;  // out_h x out_w
  int labels = 0, in_h = 0, in_w = 0, out_h = 0, out_w = 0;
  float min_depth = kDefaultMinDepth;
  float value_scale = 1.0f;  // softmax of value_scale * cost; negative for costs where low is good
  // Optional out_h x out_w: the softmax mass of the four labels around the
  // expected one (MVSNet's probability map), see depth_regression.comp.
  DeviceSpan confidence{};
  // The best label refined by a parabola through it and its neighbours instead
  // of the soft-argmin (sub-label precision for a nearly one-hot softmax).
  bool peak = false;
  // vkdps::mask_invalid_depth's rule, applied as the depth is written: where it is not
  // finite and positive or lies beyond far_limit, depth and confidence are written as 0.
  // 0: the raw depth.
  float far_limit = 0;
};

void record_depth_regression(OpContext& ctx, const DepthRegressionArgs& args);

}  // namespace vkdps::ops
