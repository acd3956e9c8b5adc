// The plane-sweep warp that builds DPSNet's cost volume, and the softmax /
// soft-argmin depth regression (with the bilinear upsampling of the cost
// volume fused in) that turns a cost volume into depth.
#pragma once

#include <array>

#include "ops/op_context.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps::ops {

// The homography of the plane at depth d maps reference pixel [x, y, 1] to
// d * M [x, y, 1] + k in the source view, with M = K_src R K_ref^-1 and
// k = K_src t, where (R, t) maps reference-camera to source-camera coordinates
// and the K are intrinsic matrices at the warped maps' scale. Row-major.
struct PlaneSweepGeometry {
  std::array<double, 9> m{};
  std::array<double, 3> k{};
};

PlaneSweepGeometry plane_sweep_geometry(const std::array<double, 9>& K_ref, const std::array<double, 9>& K_src,
                                        const std::array<double, 9>& R, const std::array<double, 3>& t);

struct PlaneSweepArgs {
  DeviceSpan reference;  // c_ref x h x w (unused when c_ref = 0)
  DeviceSpan source;     // c_src x h x w
  DeviceSpan output;     // labels x (c_ref + c_src) x h x w, label-major
  int c_ref = 0, c_src = 0, h = 0, w = 0;
  int labels = 0;
  float min_depth = kDefaultMinDepth;
  // Only labels [first_label, first_label + label_count) are written; output
  // holds labels starting at first_label (so a caller can keep a chunk only).
  int first_label = 0, label_count = 0;
  PlaneSweepGeometry geometry;
  // Test hook: at most this many labels per dispatch (0 = as many as fit a binding).
  int max_labels_per_dispatch = 0;
};

void record_plane_sweep(OpContext& ctx, const PlaneSweepArgs& args);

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
};

void record_depth_regression(OpContext& ctx, const DepthRegressionArgs& args);

// dst[n * dst_stride + i] = src[n * src_stride + i] for i < count, n < batches.
// A src_stride of 0 broadcasts one block into every batch item.
void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride);

}  // namespace vkdps::ops
