#include "ops/depth_regression.hpp"

#include "shaders/depth_regression.hpp"

namespace vkdps::ops {
namespace {

// The shader's push-constant block, field for field.
struct Params {
  uint32_t in_base, out_base, confidence_base;
  int32_t labels, in_h, in_w, out_h, out_w;
  float scale_y, scale_x, min_depth, value_scale;
  int32_t write_confidence, peak;
};

}  // namespace

void record_depth_regression(OpContext& ctx, const DepthRegressionArgs& args) {
  const size_t in_count = static_cast<size_t>(args.labels) * args.in_h * args.in_w;
  const size_t out_count = static_cast<size_t>(args.out_h) * args.out_w;
  BoundSpan in = bind_span(ctx.device, args.cost.sub(0, in_count), false);
  BoundSpan out = bind_span(ctx.device, args.depth.sub(0, out_count), true);
  const bool confidence = args.confidence.buffer != VK_NULL_HANDLE;
  // Without a confidence output the shader never writes its binding: the depth stands in.
  BoundSpan conf = confidence ? bind_span(ctx.device, args.confidence.sub(0, out_count), true) : out;
  Params pc{in.base,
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
  ctx.recorder.dispatch(ctx.pipelines.get(shaders::depth_regression, {}), bindings, &pc, sizeof(pc), args.out_w,
                        args.out_h, 1);
}

}  // namespace vkdps::ops
