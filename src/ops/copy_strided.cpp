#include "ops/copy_strided.hpp"

#include "shaders/copy_strided.spv.h"

namespace vkdps::ops {
namespace {

const vk::ShaderCode kCopy{"copy_strided", copy_strided_spv, sizeof(copy_strided_spv), 2};

struct CopyPush {
  uint32_t src_base, dst_base;
  uint32_t count, src_stride, dst_stride;
};
static_assert(sizeof(CopyPush) <= 128);

}  // namespace

void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride) {
  BoundSpan s = bind_span(ctx.device, src.sub(0, (batches - 1) * src_stride + count), false);
  BoundSpan d = bind_span(ctx.device, dst.sub(0, (batches - 1) * dst_stride + count), true);
  CopyPush pc{s.base, d.base, static_cast<uint32_t>(count), static_cast<uint32_t>(src_stride),
              static_cast<uint32_t>(dst_stride)};
  const vk::BufferBinding bindings[] = {s.binding, d.binding};
  ctx.recorder.dispatch(ctx.pipelines.get(kCopy, {}), bindings, &pc, sizeof(pc), div_up(count, 64),
                        static_cast<uint32_t>(batches), 1);
}

}  // namespace vkdps::ops
