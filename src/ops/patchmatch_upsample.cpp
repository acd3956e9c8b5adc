#include "ops/patchmatch_upsample.hpp"

#include "ops/patchmatch.hpp"
#include "shaders/patchmatch_upsample.hpp"

namespace vkdps::ops {

void record_patchmatch_upsample(OpContext& ctx, const PatchMatchUpsampleArgs& args) {
  const char* op = "patchmatch upsample";
  BoundSpan coarse =
      bind_float4s(ctx.device, args.coarse.sub(0, 4 * static_cast<size_t>(args.coarse_h) * args.coarse_w), false, op);
  BoundSpan fine =
      bind_float4s(ctx.device, args.fine.sub(0, 4 * static_cast<size_t>(args.fine_h) * args.fine_w), true, op);
  const auto& c = args.coarse_inverse_intrinsics;
  const auto& f = args.fine_inverse_intrinsics;
  const shaders::patchmatch_upsample::Params pc{.coarse_kinv0 = inverse_intrinsics_row(c, 0),
                                                .coarse_kinv1 = inverse_intrinsics_row(c, 1),
                                                .fine_kinv0 = inverse_intrinsics_row(f, 0),
                                                .fine_kinv1 = inverse_intrinsics_row(f, 1),
                                                .coarse_base = coarse.base,
                                                .fine_base = fine.base,
                                                .coarse_h = args.coarse_h,
                                                .coarse_w = args.coarse_w,
                                                .fine_h = args.fine_h,
                                                .fine_w = args.fine_w,
                                                .min_depth = args.min_depth,
                                                .max_depth = args.max_depth};
  const vk::BufferBinding bindings[] = {coarse.binding, fine.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::patchmatch_upsample>(), bindings, pc,
                        static_cast<uint32_t>(args.fine_w), static_cast<uint32_t>(args.fine_h), 1);
}

}  // namespace vkdps::ops
