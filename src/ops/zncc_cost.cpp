#include "ops/zncc_cost.hpp"

#include "shaders/zncc_cost.hpp"
#include "vkdps/error.hpp"

#include <string>

namespace vkdps::ops {

void record_zncc_cost(OpContext& ctx, const ZnccCostArgs& args) {
  // The largest radius, and the pixels of a row each invocation computes, as the shader states them.
  constexpr shaders::zncc_cost::Constants kShader{};
  if (args.radius < 1 || args.radius > kShader.MAX_RADIUS)
    throw Error(ErrorCode::LimitExceeded, "zncc cost: the window radius must be 1.." +
                                              std::to_string(kShader.MAX_RADIUS) + ", is " +
                                              std::to_string(args.radius));
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  BoundSpan ref = bind_span(ctx.device, args.reference.sub(0, plane), false);
  BoundSpan warped = bind_span(ctx.device, args.warped.sub(0, args.labels * plane), false);
  // Read-modify-write when accumulating.
  BoundSpan cost = bind_span(ctx.device, args.cost.sub(0, args.labels * plane), true);
  const shaders::zncc_cost::Params pc{.ref_base = ref.base,
                                      .warped_base = warped.base,
                                      .cost_base = cost.base,
                                      .h = args.h,
                                      .w = args.w,
                                      .labels = args.labels,
                                      .radius = args.radius,
                                      .accumulate = args.accumulate ? 1 : 0,
                                      .weight = args.weight};
  const vk::BufferBinding bindings[] = {ref.binding, warped.binding, cost.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::zncc_cost>(), bindings, pc, div_up(args.w, kShader.RUN), args.h,
                        static_cast<uint32_t>(args.labels));
}

}  // namespace vkdps::ops
