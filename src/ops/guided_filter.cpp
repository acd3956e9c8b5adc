#include "ops/guided_filter.hpp"

#include "shaders/guided_filter.hpp"

namespace vkdps::ops {
namespace {

void guided_stage(OpContext& ctx, int32_t stage, DeviceSpan in1, DeviceSpan in2, DeviceSpan stats, DeviceSpan out1,
                  DeviceSpan out2, int planes, int h, int w, float eps) {
  const size_t n = static_cast<size_t>(planes) * h * w, plane = static_cast<size_t>(h) * w;
  BoundSpan i1 = bind_span(ctx.device, in1.sub(0, n), false), i2 = bind_span(ctx.device, in2.sub(0, n), false);
  BoundSpan s = bind_span(ctx.device, stats.sub(0, 3 * plane), false);
  BoundSpan o1 = bind_span(ctx.device, out1.sub(0, n), true), o2 = bind_span(ctx.device, out2.sub(0, n), true);
  const shaders::guided_filter::Params pc{.in1_base = i1.base,
                                          .in2_base = i2.base,
                                          .stats_base = s.base,
                                          .out1_base = o1.base,
                                          .out2_base = o2.base,
                                          .h = h,
                                          .w = w,
                                          .planes = planes,
                                          .eps = eps};
  const vk::BufferBinding bindings[] = {i1.binding, i2.binding, s.binding, o1.binding, o2.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::guided_filter>({.STAGE = stage}), bindings, pc, w, h,
                        static_cast<uint32_t>(planes));
}

}  // namespace

void record_guided_coefficients(OpContext& ctx, DeviceSpan mean_p, DeviceSpan mean_ip, DeviceSpan stats, DeviceSpan a,
                                DeviceSpan b, int planes, int h, int w, float eps) {
  guided_stage(ctx, 0, mean_p, mean_ip, stats, a, b, planes, h, w, eps);
}

void record_guided_output(OpContext& ctx, DeviceSpan mean_a, DeviceSpan mean_b, DeviceSpan stats, DeviceSpan q,
                          int planes, int h, int w) {
  // Stage 1 writes only out1; out2 is bound to q as well and never written.
  guided_stage(ctx, 1, mean_a, mean_b, stats, q, q, planes, h, w, 0.0f);
}

}  // namespace vkdps::ops
