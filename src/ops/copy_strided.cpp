#include "ops/copy_strided.hpp"

#include "shaders/copy_strided.hpp"

namespace vkdps::ops {
void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride) {
  BoundSpan s = bind_span(ctx.device, src.sub(0, (batches - 1) * src_stride + count), false);
  BoundSpan d = bind_span(ctx.device, dst.sub(0, (batches - 1) * dst_stride + count), true);
  const shaders::copy_strided::Params pc{.src_base = s.base,
                                         .dst_base = d.base,
                                         .count = static_cast<uint32_t>(count),
                                         .src_stride = static_cast<uint32_t>(src_stride),
                                         .dst_stride = static_cast<uint32_t>(dst_stride)};
  const vk::BufferBinding bindings[] = {s.binding, d.binding};
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::copy_strided>(), bindings, pc, count, static_cast<uint32_t>(batches),
                        1);
}

}  // namespace vkdps::ops
