#include "ops/box_filter.hpp"

#include <string>

#include "shaders/box_filter.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
void record_box_filter(OpContext& ctx, DeviceSpan input, DeviceSpan output, DeviceSpan scratch, int planes, int h,
                       int w, int radius, const DeviceSpan* multiply_by_guide) {
  // The largest radius, and the outputs each invocation computes along its pass, as the shader states them.
  constexpr shaders::box_filter::Constants kShader{};
  if (radius < 0 || radius > kShader.MAX_RADIUS)
    throw Error(ErrorCode::LimitExceeded, "box filter: the radius must be 0.." + std::to_string(kShader.MAX_RADIUS) +
                                              ", is " + std::to_string(radius));
  const size_t n = static_cast<size_t>(planes) * h * w;
  const int32_t guided = multiply_by_guide ? 1 : 0;
  BoundSpan in = bind_span(ctx.device, input.sub(0, n), false);
  BoundSpan tmp_out = bind_span(ctx.device, scratch.sub(0, n), true);
  BoundSpan guide = multiply_by_guide
                        ? bind_span(ctx.device, multiply_by_guide->sub(0, static_cast<size_t>(h) * w), false)
                        : in;  // unused by the shader
  // The two passes differ in their buffers only.
  auto params = [&](const BoundSpan& from, const BoundSpan& guide_span, const BoundSpan& to) {
    return shaders::box_filter::Params{.in_base = from.base,
                                       .guide_base = guide_span.base,
                                       .out_base = to.base,
                                       .h = h,
                                       .w = w,
                                       .planes = planes,
                                       .radius = radius};
  };
  const vk::BufferBinding pass0[] = {in.binding, guide.binding, tmp_out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::box_filter>({.VERTICAL = 0, .MULTIPLY_BY_GUIDE = guided}), pass0,
                        params(in, guide, tmp_out), div_up(w, kShader.RUN), h, static_cast<uint32_t>(planes));
  BoundSpan tmp_in = bind_span(ctx.device, scratch.sub(0, n), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, n), true);
  const vk::BufferBinding pass1[] = {tmp_in.binding, tmp_in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::box_filter>({.VERTICAL = 1, .MULTIPLY_BY_GUIDE = 0}), pass1,
                        params(tmp_in, tmp_in, out), w, div_up(h, kShader.RUN), static_cast<uint32_t>(planes));
}

}  // namespace vkdps::ops
