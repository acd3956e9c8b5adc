// A strided block copy (copy_strided.comp): the net's gathers and broadcasts
// between cost-volume layouts.
#pragma once

#include <cstddef>

#include "ops/op_context.hpp"

namespace vkdps::ops {

// dst[n * dst_stride + i] = src[n * src_stride + i] for i < count, n < batches.
// A src_stride of 0 broadcasts one block into every batch item.
void record_copy_strided(OpContext& ctx, DeviceSpan src, DeviceSpan dst, size_t count, size_t batches,
                         size_t src_stride, size_t dst_stride);

}  // namespace vkdps::ops
