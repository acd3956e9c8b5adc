#include "ops/box_filter.hpp"

#include <string>

#include "shaders/box_filter.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// The shader's push-constant block, field for field.
struct Params {
  uint32_t in_base, guide_base, out_base;
  int32_t h, w, planes, radius;
};

}  // namespace

void record_box_filter(OpContext& ctx, DeviceSpan input, DeviceSpan output, DeviceSpan scratch, int planes, int h,
                       int w, int radius, const DeviceSpan* multiply_by_guide) {
  if (radius < 0 || radius > kMaxBoxRadius)
    throw Error(ErrorCode::LimitExceeded, "box filter: the radius must be 0.." + std::to_string(kMaxBoxRadius) +
                                              ", is " + std::to_string(radius));
  // Each invocation computes a run of this many outputs along its pass (box_filter.comp).
  constexpr int kRun = 8;
  const size_t n = static_cast<size_t>(planes) * h * w;
  const uint32_t guided = multiply_by_guide ? 1u : 0u;
  BoundSpan in = bind_span(ctx.device, input.sub(0, n), false);
  BoundSpan tmp_out = bind_span(ctx.device, scratch.sub(0, n), true);
  BoundSpan guide = multiply_by_guide
                        ? bind_span(ctx.device, multiply_by_guide->sub(0, static_cast<size_t>(h) * w), false)
                        : in;  // unused by the shader
  Params pc{in.base, guide.base, tmp_out.base, h, w, planes, radius};
  const vk::BufferBinding pass0[] = {in.binding, guide.binding, tmp_out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(shaders::box_filter, {{"VERTICAL", 0u}, {"MULTIPLY_BY_GUIDE", guided}}),
                        pass0, &pc, sizeof(pc), div_up(w, kRun), h, static_cast<uint32_t>(planes));
  BoundSpan tmp_in = bind_span(ctx.device, scratch.sub(0, n), false);
  BoundSpan out = bind_span(ctx.device, output.sub(0, n), true);
  pc = {tmp_in.base, tmp_in.base, out.base, h, w, planes, radius};
  const vk::BufferBinding pass1[] = {tmp_in.binding, tmp_in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(shaders::box_filter, {{"VERTICAL", 1u}, {"MULTIPLY_BY_GUIDE", 0u}}), pass1,
                        &pc, sizeof(pc), w, div_up(h, kRun), static_cast<uint32_t>(planes));
}

}  // namespace vkdps::ops
