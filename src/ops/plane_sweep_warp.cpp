#include "ops/plane_sweep_warp.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <string>

#include "shaders/plane_sweep_warp.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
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
  const bool packed = args.layout == ChannelLayout::Packed4;
  if (packed && (args.c_ref % 4 != 0 || args.c_src % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "plane sweep: a packed layout needs multiples of 4 channels, got " +
                                                std::to_string(args.c_ref) + " + " + std::to_string(args.c_src));
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const size_t label_size = (args.c_ref + args.c_src) * plane;
  const size_t limit = max_binding_elements(ctx.device);
  if (label_size > limit)
    throw Error(ErrorCode::LimitExceeded, "plane sweep: one label of the cost volume exceeds the binding limit");
  int chunk = static_cast<int>(std::min<size_t>(limit / label_size, static_cast<size_t>(args.label_count)));
  if (args.max_labels_per_dispatch > 0) chunk = std::min(chunk, args.max_labels_per_dispatch);
  const auto& g = args.geometry;
  const VkFormat format = packed ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT;
  // The reference binding is unused when c_ref = 0: bind the source in its place.
  DeviceSpan ref_span =
      args.c_ref > 0 ? args.reference.sub(0, args.c_ref * plane) : args.source.sub(0, args.c_src * plane);
  BoundSpan ref = bind_texels(ctx.device, ref_span, format);
  BoundSpan src = bind_texels(ctx.device, args.source.sub(0, args.c_src * plane), format);
  const auto& pipeline = ctx.pipelines.get<shaders::plane_sweep_warp>({.PACKED = packed ? 1 : 0});
  // The rows of M in xyz and k in w.
  auto row = [&](int r) {
    return std::array<float, 4>{static_cast<float>(g.m[3 * r]), static_cast<float>(g.m[3 * r + 1]),
                                static_cast<float>(g.m[3 * r + 2]), static_cast<float>(g.k[r])};
  };
  for (int l0 = args.first_label; l0 < args.first_label + args.label_count; l0 += chunk) {
    const int count = std::min(chunk, args.first_label + args.label_count - l0);
    BoundSpan out = bind_output(ctx.device, args.output.sub((l0 - args.first_label) * label_size, count * label_size),
                                packed, "plane sweep");
    const shaders::plane_sweep_warp::Params pc{.m0 = row(0),
                                               .m1 = row(1),
                                               .m2 = row(2),
                                               .ref_base = static_cast<int32_t>(ref.base),
                                               .src_base = static_cast<int32_t>(src.base),
                                               .out_base = static_cast<int32_t>(out.base),
                                               .c_ref = args.c_ref,
                                               .c_src = args.c_src,
                                               .h = args.h,
                                               .w = args.w,
                                               .labels = args.labels,
                                               .first_label = l0,
                                               .out_label_first = l0,
                                               .min_depth = args.min_depth};
    const vk::BufferBinding bindings[] = {ref.binding, src.binding, out.binding};
    ctx.recorder.dispatch(pipeline, bindings, pc, args.w, args.h, static_cast<uint32_t>(count));
  }
}

}  // namespace vkdps::ops
