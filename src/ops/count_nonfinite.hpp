// The NaNs and infinities in a span (count_nonfinite.comp): DPSNet's forward
// checks each stage's output with it, so a forward that overflowed is refused
// naming the stage, not returned as a map of one depth.
#pragma once

#include <cstddef>

#include "ops/op_context.hpp"

namespace vkdps::ops {

// Adds the number of non-finite floats in `values` to the uint32 at index
// `slot` of `counts` (a span of uint32 counters, zeroed by the caller).
void record_count_nonfinite(OpContext& ctx, DeviceSpan values, DeviceSpan counts, size_t slot);

}  // namespace vkdps::ops
