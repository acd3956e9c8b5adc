// The plane-sweep warp that builds DPSNet's cost volume (plane_sweep_warp.comp).
#pragma once

#include <array>

#include "ops/op_context.hpp"
#include "vkdps/defaults.hpp"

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
  // The layout of the features and of each label of the output (Packed4: c_ref and c_src
  // multiples of 4).
  ChannelLayout layout = ChannelLayout::Planar;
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

}  // namespace vkdps::ops
