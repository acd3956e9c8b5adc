#include "ops/patchmatch_upsample.hpp"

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
  const shaders::patchmatch_upsample::Params pc{.coarse_kinv0 = {c[0], c[1], c[2], c[3]},
                                                .coarse_kinv1 = {c[4], c[5], c[6], c[7]},
                                                .fine_kinv0 = {f[0], f[1], f[2], f[3]},
                                                .fine_kinv1 = {f[4], f[5], f[6], f[7]},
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
