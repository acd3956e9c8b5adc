#include "ops/count_nonfinite.hpp"

#include <algorithm>

#include "shaders/count_nonfinite.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {

void record_count_nonfinite(OpContext& ctx, DeviceSpan values, DeviceSpan counts, size_t slot) {
  if (slot >= counts.count) throw Error(ErrorCode::InvalidArgument, "count_nonfinite: slot beyond the counters");
  constexpr size_t kPerInvocation = 64;  // the shader's
  const BoundSpan c = bind_span(ctx.device, counts, true);
  // A span beyond one binding is counted a binding's worth at a time.
  const size_t chunk = max_binding_elements(ctx.device) / kPerInvocation * kPerInvocation;
  for (size_t first = 0; first < values.count; first += chunk) {
    const size_t n = std::min(chunk, values.count - first);
    const BoundSpan x = bind_span(ctx.device, values.sub(first, n), false);
    const shaders::count_nonfinite::Params pc{.x_base = x.base,
                                              .count = static_cast<uint32_t>(n),
                                              .counts_base = c.base,
                                              .slot = static_cast<uint32_t>(slot)};
    const vk::BufferBinding bindings[] = {x.binding, c.binding};
    ctx.recorder.dispatch(ctx.pipelines.get<shaders::count_nonfinite>(), bindings, pc,
                          (n + kPerInvocation - 1) / kPerInvocation, 1, 1);
  }
}

}  // namespace vkdps::ops
