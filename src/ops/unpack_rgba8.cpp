#include "ops/unpack_rgba8.hpp"

#include "shaders/unpack_rgba8.hpp"

namespace vkdps::ops {
void record_unpack_rgba8(OpContext& ctx, DeviceSpan pixels, DeviceSpan planes, size_t count) {
  BoundSpan in = bind_span(ctx.device, pixels.sub(0, count), false);
  BoundSpan out = bind_span(ctx.device, planes.sub(0, 3 * count), true);
  const shaders::unpack_rgba8::Params pc{
      .in_base = in.base, .out_base = out.base, .count = static_cast<uint32_t>(count)};
  const vk::BufferBinding bindings[] = {in.binding, out.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::unpack_rgba8>(), bindings, pc, count, 1, 1);
}

std::vector<uint32_t> pack_rgba8(const uint8_t* rgb, size_t count) {
  std::vector<uint32_t> words(count);
  for (size_t i = 0; i < count; ++i)
    words[i] = rgb[3 * i] | (rgb[3 * i + 1] << 8) | (static_cast<uint32_t>(rgb[3 * i + 2]) << 16) | 0xff000000u;
  return words;
}

}  // namespace vkdps::ops
