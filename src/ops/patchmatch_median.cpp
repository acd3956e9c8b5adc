#include "ops/patchmatch_median.hpp"

#include "ops/patchmatch.hpp"
#include "shaders/patchmatch_median.hpp"

namespace vkdps::ops {

void record_patchmatch_median(OpContext& ctx, const PatchMatchMedianArgs& args) {
  const size_t elements = 4 * static_cast<size_t>(args.h) * args.w;
  BoundSpan depth = bind_texels(ctx.device, args.planes.sub(0, elements), VK_FORMAT_R32_SFLOAT);
  BoundSpan planes = bind_float4s(ctx.device, args.planes.sub(0, elements), false, "patchmatch median");
  BoundSpan filtered = bind_float4s(ctx.device, args.filtered.sub(0, elements), true, "patchmatch median");
  const auto& k = args.inverse_intrinsics;
  const shaders::patchmatch_median::Params pc{.kinv0 = inverse_intrinsics_row(k, 0),
                                              .kinv1 = inverse_intrinsics_row(k, 1),
                                              .depth_base = depth.base,
                                              .plane_base = planes.base,
                                              .filtered_base = filtered.base,
                                              .h = args.h,
                                              .w = args.w,
                                              .radius = args.radius,
                                              .min_depth = args.min_depth,
                                              .max_depth = args.max_depth};
  const vk::BufferBinding bindings[] = {depth.binding, planes.binding, filtered.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::patchmatch_median>(), bindings, pc, static_cast<uint32_t>(args.w),
                        static_cast<uint32_t>(args.h), 1);
}

}  // namespace vkdps::ops
