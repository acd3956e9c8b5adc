#include "ops/depth_regression.hpp"

#include <algorithm>
#include <cfloat>

#include "shaders/depth_regression.hpp"

namespace vkdps::ops {
void record_depth_regression(OpContext& ctx, const DepthRegressionArgs& args) {
  const size_t in_count = static_cast<size_t>(args.labels) * args.in_h * args.in_w;
  const size_t out_count = static_cast<size_t>(args.out_h) * args.out_w;
  BoundSpan in = bind_texels(ctx.device, args.cost.sub(0, in_count), VK_FORMAT_R32_SFLOAT);
  BoundSpan out = bind_span(ctx.device, args.depth.sub(0, out_count), true);
  const bool confidence = args.confidence.buffer != VK_NULL_HANDLE;
  // Without a confidence output the shader never writes its binding: the depth stands in.
  BoundSpan conf = confidence ? bind_span(ctx.device, args.confidence.sub(0, out_count), true) : out;
  const shaders::depth_regression::Params pc{.in_base = in.base,
                                             .out_base = out.base,
                                             .confidence_base = conf.base,
                                             .labels = args.labels,
                                             .in_h = args.in_h,
                                             .in_w = args.in_w,
                                             .out_h = args.out_h,
                                             .out_w = args.out_w,
                                             .scale_y = static_cast<float>(args.in_h) / args.out_h,
                                             .scale_x = static_cast<float>(args.in_w) / args.out_w,
                                             .min_depth = args.min_depth,
                                             .value_scale = args.value_scale,
                                             .write_confidence = confidence ? 1 : 0,
                                             .peak = args.peak ? 1 : 0,
                                             // Finite, so that the shader's range test also
                                             // rejects an infinite depth under an infinite limit.
                                             .far_limit = std::min(args.far_limit, FLT_MAX)};
  const vk::BufferBinding bindings[] = {in.binding, out.binding, conf.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::depth_regression>(), bindings, pc, args.out_w, args.out_h, 1);
}

}  // namespace vkdps::ops
