#include "ops/avgpool2d.hpp"

#include <string>

#include "shaders/avgpool2d.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
void record_avgpool2d(OpContext& ctx, DeviceSpan input, DeviceSpan output, int channels, int in_h, int in_w, int kernel,
                      ChannelLayout layout) {
  const int out_h = in_h / kernel, out_w = in_w / kernel;
  if (kernel <= 0 || out_h == 0 || out_w == 0)
    throw Error(ErrorCode::InvalidArgument, "avgpool2d: a " + std::to_string(in_h) + "x" + std::to_string(in_w) +
                                                " map is smaller than the " + std::to_string(kernel) + "x" +
                                                std::to_string(kernel) + " window");
  check_packed_channels(layout, channels, "avgpool2d");
  BoundSpan in = bind_span(ctx.device, input.sub(0, static_cast<size_t>(channels) * in_h * in_w), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, static_cast<size_t>(channels) * out_h * out_w), true);
  const shaders::avgpool2d::Params pc{.in_base = in.base,
                                      .out_base = out.base,
                                      .channels = channels,
                                      .in_h = in_h,
                                      .in_w = in_w,
                                      .out_h = out_h,
                                      .out_w = out_w,
                                      .kernel = kernel,
                                      .packed = layout == ChannelLayout::Packed4 ? 1 : 0};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::avgpool2d>(), bindings, pc, out_w, out_h,
                        static_cast<uint32_t>(channels));
}

}  // namespace vkdps::ops
