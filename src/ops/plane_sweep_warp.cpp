#include "ops/plane_sweep_warp.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <string>

#include "shaders/plane_sweep_warp.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// The shader's push-constant block, field for field.
struct Params {
  float m0[4], m1[4], m2[4];
  uint32_t ref_base, src_base, out_base;
  int32_t c_ref, c_src, h, w;
  int32_t labels, first_label, out_label_first;
  float min_depth;
};

}  // namespace

PlaneSweepGeometry plane_sweep_geometry(const std::array<double, 9>& K_ref, const std::array<double, 9>& K_src,
                                        const std::array<double, 9>& R, const std::array<double, 3>& t) {
  using RowMajor3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  Eigen::Matrix3d k_ref = Eigen::Map<const RowMajor3>(K_ref.data());
  Eigen::Matrix3d k_src = Eigen::Map<const RowMajor3>(K_src.data());
  Eigen::Matrix3d r = Eigen::Map<const RowMajor3>(R.data());
  Eigen::Vector3d tv(t[0], t[1], t[2]);
  RowMajor3 m = k_src * r * k_ref.inverse();
  Eigen::Vector3d kt = k_src * tv;
  PlaneSweepGeometry g;
  std::copy(m.data(), m.data() + 9, g.m.begin());
  g.k = {kt[0], kt[1], kt[2]};
  return g;
}

void record_plane_sweep(OpContext& ctx, const PlaneSweepArgs& args) {
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const size_t label_size = (args.c_ref + args.c_src) * plane;
  const size_t limit = max_binding_elements(ctx.device);
  if (label_size > limit)
    throw Error(ErrorCode::LimitExceeded, "plane sweep: one label of the cost volume exceeds the binding limit");
  int chunk = static_cast<int>(std::min<size_t>(limit / label_size, static_cast<size_t>(args.label_count)));
  if (args.max_labels_per_dispatch > 0) chunk = std::min(chunk, args.max_labels_per_dispatch);
  const auto& g = args.geometry;
  // The reference binding is unused when c_ref = 0: bind the source in its place.
  DeviceSpan ref_span = args.c_ref > 0 ? args.reference.sub(0, args.c_ref * plane) : args.source.sub(0, plane);
  BoundSpan ref = bind_span(ctx.device, ref_span, false);
  BoundSpan src = bind_span(ctx.device, args.source.sub(0, args.c_src * plane), false);
  const auto& pipeline = ctx.pipelines.get(shaders::plane_sweep_warp, {});
  for (int l0 = args.first_label; l0 < args.first_label + args.label_count; l0 += chunk) {
    const int count = std::min(chunk, args.first_label + args.label_count - l0);
    BoundSpan out =
        bind_span(ctx.device, args.output.sub((l0 - args.first_label) * label_size, count * label_size), true);
    Params pc{};
    for (int c = 0; c < 3; ++c) {
      pc.m0[c] = static_cast<float>(g.m[c]);
      pc.m1[c] = static_cast<float>(g.m[3 + c]);
      pc.m2[c] = static_cast<float>(g.m[6 + c]);
    }
    pc.m0[3] = static_cast<float>(g.k[0]);
    pc.m1[3] = static_cast<float>(g.k[1]);
    pc.m2[3] = static_cast<float>(g.k[2]);
    pc.ref_base = ref.base;
    pc.src_base = src.base;
    pc.out_base = out.base;
    pc.c_ref = args.c_ref;
    pc.c_src = args.c_src;
    pc.h = args.h;
    pc.w = args.w;
    pc.labels = args.labels;
    pc.first_label = l0;
    pc.out_label_first = l0;
    pc.min_depth = args.min_depth;
    const vk::BufferBinding bindings[] = {ref.binding, src.binding, out.binding};
    ctx.recorder.dispatch(pipeline, bindings, &pc, sizeof(pc), args.w, args.h, static_cast<uint32_t>(count));
  }
}

}  // namespace vkdps::ops
