#include "ops/patchmatch_median.hpp"

#include "shaders/patchmatch_median.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {

void record_patchmatch_median(OpContext& ctx, const PatchMatchMedianArgs& args) {
  const size_t elements = 4 * static_cast<size_t>(args.h) * args.w;
  BoundSpan depth = bind_texels(ctx.device, args.planes.sub(0, elements), VK_FORMAT_R32_SFLOAT);
  BoundSpan planes = bind_span(ctx.device, args.planes.sub(0, elements), false);
  BoundSpan filtered = bind_span(ctx.device, args.filtered.sub(0, elements), true);
  // The storage bases count vec4s.
  if (planes.base % 4 || filtered.base % 4)
    throw Error(ErrorCode::InvalidArgument, "patchmatch median: the planes must start on a 16-byte boundary");
  const auto& k = args.inverse_intrinsics;
  const shaders::patchmatch_median::Params pc{.kinv0 = {k[0], k[1], k[2], k[3]},
                                              .kinv1 = {k[4], k[5], k[6], k[7]},
                                              .depth_base = depth.base,
                                              .plane_base = planes.base / 4,
                                              .filtered_base = filtered.base / 4,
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
