#include "ops/copy_strided.hpp"

#include "shaders/copy_strided.hpp"

namespace vkdps::ops {
namespace {

// The shader's push-constant block, field for field.
struct Params {
  uint32_t src_base, dst_base;
  uint32_t count, src_stride, dst_stride;
};

}  // namespace

void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride) {
  BoundSpan s = bind_span(ctx.device, src.sub(0, (batches - 1) * src_stride + count), false);
  BoundSpan d = bind_span(ctx.device, dst.sub(0, (batches - 1) * dst_stride + count), true);
  Params pc{s.base, d.base, static_cast<uint32_t>(count), static_cast<uint32_t>(src_stride),
            static_cast<uint32_t>(dst_stride)};
  const vk::BufferBinding bindings[] = {s.binding, d.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(shaders::copy_strided, {}), bindings, &pc, sizeof(pc), count,
                        static_cast<uint32_t>(batches), 1);
}

}  // namespace vkdps::ops
