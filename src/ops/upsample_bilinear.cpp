#include "ops/upsample_bilinear.hpp"

#include "shaders/upsample_bilinear.hpp"

namespace vkdps::ops {
void record_upsample_bilinear(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w,
                              int out_h, int out_w, ChannelLayout layout) {
  check_packed_channels(layout, channels, "upsample_bilinear");
  BoundSpan in = bind_span(ctx.device, input.sub(0, static_cast<size_t>(channels) * in_h * in_w), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, static_cast<size_t>(channels) * out_h * out_w), true);
  const shaders::upsample_bilinear::Params pc{.in_base = in.base,
                                              .out_base = out.base,
                                              .channels = channels,
                                              .in_h = in_h,
                                              .in_w = in_w,
                                              .out_h = out_h,
                                              .out_w = out_w,
                                              .scale_y = static_cast<float>(in_h) / out_h,
                                              .scale_x = static_cast<float>(in_w) / out_w,
                                              .packed = layout == ChannelLayout::Packed4 ? 1 : 0};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::upsample_bilinear>(), bindings, pc, out_w, out_h,
                        static_cast<uint32_t>(channels));
}

}  // namespace vkdps::ops
