#include "ops/pooling.hpp"

#include <string>

#include "shaders/avgpool2d.spv.h"
#include "shaders/upsample_bilinear.spv.h"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

const vk::ShaderCode kAvgPool{"avgpool2d", avgpool2d_spv, sizeof(avgpool2d_spv), 2};
const vk::ShaderCode kUpsample{"upsample_bilinear", upsample_bilinear_spv, sizeof(upsample_bilinear_spv), 2};

struct AvgPoolPush {
  uint32_t in_base, out_base;
  int32_t channels, in_h, in_w, out_h, out_w, kernel;
};
static_assert(sizeof(AvgPoolPush) <= 128);

struct UpsamplePush {
  uint32_t in_base, out_base;
  int32_t channels, in_h, in_w, out_h, out_w;
  float scale_y, scale_x;
};
static_assert(sizeof(UpsamplePush) <= 128);

}  // namespace

void record_avgpool2d(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                      int kernel) {
  const int out_h = in_h / kernel, out_w = in_w / kernel;
  if (kernel <= 0 || out_h == 0 || out_w == 0)
    throw Error(ErrorCode::InvalidArgument, "avgpool2d: a " + std::to_string(in_h) + "x" + std::to_string(in_w) +
                                                " map is smaller than the " + std::to_string(kernel) + "x" +
                                                std::to_string(kernel) + " window");
  BoundSpan in = bind_span(ctx.device, input.sub(0, static_cast<size_t>(channels) * in_h * in_w), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, static_cast<size_t>(channels) * out_h * out_w), true);
  AvgPoolPush pc{in.base, out.base, channels, in_h, in_w, out_h, out_w, kernel};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kAvgPool, {}), bindings, &pc, sizeof(pc), div_up(out_w, 8), div_up(out_h, 8),
                        static_cast<uint32_t>(channels));
}

void record_upsample_bilinear(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                              int out_h, int out_w) {
  BoundSpan in = bind_span(ctx.device, input.sub(0, static_cast<size_t>(channels) * in_h * in_w), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, static_cast<size_t>(channels) * out_h * out_w), true);
  UpsamplePush pc{in.base,
                  out.base,
                  channels,
                  in_h,
                  in_w,
                  out_h,
                  out_w,
                  static_cast<float>(in_h) / out_h,
                  static_cast<float>(in_w) / out_w};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kUpsample, {}), bindings, &pc, sizeof(pc), div_up(out_w, 8), div_up(out_h, 8),
                        static_cast<uint32_t>(channels));
}

}  // namespace vkdps::ops
