#include "ops/plane_sweep.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <string>

#include "shaders/copy_strided.spv.h"
#include "shaders/depth_regression.spv.h"
#include "shaders/plane_sweep_warp.spv.h"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

const vk::ShaderCode kWarp{"plane_sweep_warp", plane_sweep_warp_spv, sizeof(plane_sweep_warp_spv), 3};
const vk::ShaderCode kRegression{"depth_regression", depth_regression_spv, sizeof(depth_regression_spv), 3};
const vk::ShaderCode kCopy{"copy_strided", copy_strided_spv, sizeof(copy_strided_spv), 2};

struct WarpPush {
  float m0[4], m1[4], m2[4];
  uint32_t ref_base, src_base, out_base;
  int32_t c_ref, c_src, h, w;
  int32_t labels, first_label, out_label_first;
  float min_depth;
};
static_assert(sizeof(WarpPush) <= 128);

struct RegressionPush {
  uint32_t in_base, out_base, confidence_base;
  int32_t labels, in_h, in_w, out_h, out_w;
  float scale_y, scale_x, min_depth, value_scale;
  int32_t write_confidence, peak;
};
static_assert(sizeof(RegressionPush) <= 128);

struct CopyPush {
  uint32_t src_base, dst_base;
  uint32_t count, src_stride, dst_stride;
};
static_assert(sizeof(CopyPush) <= 128);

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
  const auto& pipeline = ctx.pipelines.get(kWarp, {});
  for (int l0 = args.first_label; l0 < args.first_label + args.label_count; l0 += chunk) {
    const int count = std::min(chunk, args.first_label + args.label_count - l0);
    BoundSpan out =
        bind_span(ctx.device, args.output.sub((l0 - args.first_label) * label_size, count * label_size), true);
    WarpPush pc{};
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
    ctx.recorder.dispatch(pipeline, bindings, &pc, sizeof(pc), div_up(args.w, 8), div_up(args.h, 8),
                          static_cast<uint32_t>(count));
  }
}

void record_depth_regression(OpContext& ctx, const DepthRegressionArgs& args) {
  const size_t in_count = static_cast<size_t>(args.labels) * args.in_h * args.in_w;
  const size_t out_count = static_cast<size_t>(args.out_h) * args.out_w;
  BoundSpan in = bind_span(ctx.device, args.cost.sub(0, in_count), false);
  BoundSpan out = bind_span(ctx.device, args.depth.sub(0, out_count), true);
  const bool confidence = args.confidence.buffer != VK_NULL_HANDLE;
  // Without a confidence output the shader never writes its binding: the depth stands in.
  BoundSpan conf = confidence ? bind_span(ctx.device, args.confidence.sub(0, out_count), true) : out;
  RegressionPush pc{in.base,
                    out.base,
                    conf.base,
                    args.labels,
                    args.in_h,
                    args.in_w,
                    args.out_h,
                    args.out_w,
                    static_cast<float>(args.in_h) / args.out_h,
                    static_cast<float>(args.in_w) / args.out_w,
                    args.min_depth,
                    args.value_scale,
                    confidence ? 1 : 0,
                    args.peak ? 1 : 0};
  const vk::BufferBinding bindings[] = {in.binding, out.binding, conf.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kRegression, {}), bindings, &pc, sizeof(pc), div_up(args.out_w, 8),
                        div_up(args.out_h, 8), 1);
}

void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride) {
  BoundSpan s = bind_span(ctx.device, src.sub(0, (batches - 1) * src_stride + count), false);
  BoundSpan d = bind_span(ctx.device, dst.sub(0, (batches - 1) * dst_stride + count), true);
  CopyPush pc{s.base, d.base, static_cast<uint32_t>(count), static_cast<uint32_t>(src_stride),
              static_cast<uint32_t>(dst_stride)};
  const vk::BufferBinding bindings[] = {s.binding, d.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kCopy, {}), bindings, &pc, sizeof(pc), div_up(count, 64),
                        static_cast<uint32_t>(batches), 1);
}

}  // namespace vkdps::ops
