#include "ops/avgpool2d.hpp"

#include <string>

#include "shaders/avgpool2d.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// The shader's push-constant block, field for field.
struct Params {
  uint32_t in_base, out_base;
  int32_t channels, in_h, in_w, out_h, out_w, kernel;
};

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
  Params pc{in.base, out.base, channels, in_h, in_w, out_h, out_w, kernel};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(shaders::avgpool2d, {}), bindings, &pc, sizeof(pc), out_w, out_h,
                        static_cast<uint32_t>(channels));
}

}  // namespace vkdps::ops
