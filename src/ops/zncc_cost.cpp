#include "ops/cost_filtering.hpp"

#include "shaders/box_filter.spv.h"
#include "shaders/guided_filter.spv.h"
#include "shaders/zncc_cost.spv.h"
#include "vkdps/error.hpp"

#include <string>

namespace vkdps::ops {
namespace {

const vk::ShaderCode kZncc{"zncc_cost", zncc_cost_spv, sizeof(zncc_cost_spv), 3};
const vk::ShaderCode kBox{"box_filter", box_filter_spv, sizeof(box_filter_spv), 3};
const vk::ShaderCode kGuided{"guided_filter", guided_filter_spv, sizeof(guided_filter_spv), 5};

struct ZnccPush {
  uint32_t ref_base, warped_base, cost_base;
  int32_t h, w, labels, radius, accumulate;
  float weight;
};
static_assert(sizeof(ZnccPush) <= 128);

struct BoxPush {
  uint32_t in_base, guide_base, out_base;
  int32_t h, w, planes, radius;
};
static_assert(sizeof(BoxPush) <= 128);

struct GuidedPush {
  uint32_t in1_base, in2_base, stats_base, out1_base, out2_base;
  int32_t h, w, planes;
  float eps;
};
static_assert(sizeof(GuidedPush) <= 128);

void guided_stage(OpContext& ctx, uint32_t stage, DeviceSpan in1, DeviceSpan in2, DeviceSpan stats, DeviceSpan out1,
                  DeviceSpan out2, int planes, int h, int w, float eps) {
  const size_t n = static_cast<size_t>(planes) * h * w, plane = static_cast<size_t>(h) * w;
  BoundSpan i1 = bind_span(ctx.device, in1.sub(0, n), false), i2 = bind_span(ctx.device, in2.sub(0, n), false);
  BoundSpan s = bind_span(ctx.device, stats.sub(0, 3 * plane), false);
  BoundSpan o1 = bind_span(ctx.device, out1.sub(0, n), true), o2 = bind_span(ctx.device, out2.sub(0, n), true);
  GuidedPush pc{i1.base, i2.base, s.base, o1.base, o2.base, h, w, planes, eps};
  const vk::BufferBinding bindings[] = {i1.binding, i2.binding, s.binding, o1.binding, o2.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kGuided, {stage}), bindings, &pc, sizeof(pc), div_up(w, 8), div_up(h, 8),
                        static_cast<uint32_t>(planes));
}

}  // namespace

void record_zncc_cost(OpContext& ctx, const ZnccCostArgs& args) {
  if (args.radius < 1 || args.radius > kMaxZnccRadius)
    throw Error(ErrorCode::LimitExceeded, "zncc cost: the window radius must be 1.." + std::to_string(kMaxZnccRadius) +
                                              ", is " + std::to_string(args.radius));
  // Each invocation computes a run of this many pixels of a row (zncc_cost.comp).
  constexpr int kRun = 8;
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  BoundSpan ref = bind_span(ctx.device, args.reference.sub(0, plane), false);
  BoundSpan warped = bind_span(ctx.device, args.warped.sub(0, args.labels * plane), false);
  // Read-modify-write when accumulating.
  BoundSpan cost = bind_span(ctx.device, args.cost.sub(0, args.labels * plane), true);
  ZnccPush pc{ref.base,   warped.base, cost.base, args.h, args.w, args.labels, args.radius, args.accumulate ? 1 : 0,
              args.weight};
  const vk::BufferBinding bindings[] = {ref.binding, warped.binding, cost.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kZncc, {}), bindings, &pc, sizeof(pc), div_up(div_up(args.w, kRun), 8),
                        div_up(args.h, 8), static_cast<uint32_t>(args.labels));
}

void record_box_filter(OpContext& ctx, DeviceSpan input, DeviceSpan output, DeviceSpan scratch, int planes, int h,
                       int w, int radius, const DeviceSpan* multiply_by_guide) {
  if (radius < 0 || radius > kMaxBoxRadius)
    throw Error(ErrorCode::LimitExceeded, "box filter: the radius must be 0.." + std::to_string(kMaxBoxRadius) +
                                              ", is " + std::to_string(radius));
  // Each invocation computes a run of this many outputs along its pass (box_filter.comp).
  constexpr int kRun = 8;
  const size_t n = static_cast<size_t>(planes) * h * w;
  const uint32_t guided = multiply_by_guide ? 1u : 0u;
  BoundSpan in = bind_span(ctx.device, input.sub(0, n), false);
  BoundSpan tmp_out = bind_span(ctx.device, scratch.sub(0, n), true);
  BoundSpan guide = multiply_by_guide
                        ? bind_span(ctx.device, multiply_by_guide->sub(0, static_cast<size_t>(h) * w), false)
                        : in;  // unused by the shader
  BoxPush pc{in.base, guide.base, tmp_out.base, h, w, planes, radius};
  const vk::BufferBinding pass0[] = {in.binding, guide.binding, tmp_out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kBox, {0u, guided}), pass0, &pc, sizeof(pc), div_up(div_up(w, kRun), 8),
                        div_up(h, 8), static_cast<uint32_t>(planes));
  BoundSpan tmp_in = bind_span(ctx.device, scratch.sub(0, n), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, n), true);
  pc = {tmp_in.base, tmp_in.base, out.base, h, w, planes, radius};
  const vk::BufferBinding pass1[] = {tmp_in.binding, tmp_in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kBox, {1u, 0u}), pass1, &pc, sizeof(pc), div_up(w, 8),
                        div_up(div_up(h, kRun), 8), static_cast<uint32_t>(planes));
}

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
