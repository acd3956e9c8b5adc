#include "ops/patchmatch_fill.hpp"

#include "ops/patchmatch.hpp"
#include "shaders/patchmatch_fill.hpp"
#include "shaders/patchmatch_fill_scan.hpp"

namespace vkdps::ops {

size_t patchmatch_fill_nearest_elements(int h, int w) { return 4 * static_cast<size_t>(h) * w; }

int patchmatch_fill_inset() { return shaders::patchmatch_fill_scan::Constants{}.FILL_INSET; }

void record_patchmatch_fill(OpContext& ctx, const PatchMatchFillArgs& args) {
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  BoundSpan planes = bind_float4s(ctx.device, args.planes.sub(0, 4 * plane), false, "patchmatch fill");
  BoundSpan costs = bind_span(ctx.device, args.costs.sub(0, plane), false);
  BoundSpan filled = bind_float4s(ctx.device, args.filled.sub(0, 4 * plane), true, "patchmatch fill");
  const bool fill = args.below_confidence > 0;
  BoundSpan nearest =
      bind_span(ctx.device, args.nearest.sub(0, patchmatch_fill_nearest_elements(args.h, args.w)), fill);
  if (fill) {
    const shaders::patchmatch_fill_scan::Params pc{.plane_base = planes.base,
                                                   .cost_base = costs.base,
                                                   .nearest_base = nearest.base,
                                                   .h = args.h,
                                                   .w = args.w,
                                                   .below_confidence = args.below_confidence,
                                                   .max_cost = args.max_cost};
    const vk::BufferBinding bindings[] = {planes.binding, costs.binding, nearest.binding};
    ctx.recorder.dispatch(ctx.pipelines.get<shaders::patchmatch_fill_scan>(), bindings, pc,
                          static_cast<uint32_t>(std::max(args.h, args.w)), 4, 1);
  }
  const auto& k = args.inverse_intrinsics;
  const shaders::patchmatch_fill::Params pc{.kinv0 = inverse_intrinsics_row(k, 0),
                                            .kinv1 = inverse_intrinsics_row(k, 1),
                                            .plane_base = planes.base,
                                            .cost_base = costs.base,
                                            .nearest_base = nearest.base,
                                            .filled_base = filled.base,
                                            .h = args.h,
                                            .w = args.w,
                                            .max_cost = args.max_cost,
                                            .below_confidence = args.below_confidence,
                                            .max_change = args.max_change,
                                            .min_depth = args.min_depth,
                                            .max_depth = args.max_depth,
                                            .distance = fill ? args.distance : 0};
  const vk::BufferBinding bindings[] = {planes.binding, costs.binding, nearest.binding, filled.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::patchmatch_fill>(), bindings, pc, static_cast<uint32_t>(args.w),
                        static_cast<uint32_t>(args.h), 1);
}

}  // namespace vkdps::ops
