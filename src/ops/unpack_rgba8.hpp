// Image input: RGBA8 pixels (from host memory or an application's VkImage or
// VkBuffer, copied into a device buffer) to DPSNet's normalised planar RGB.
#pragma once

#include <cstdint>
#include <vector>

#include "ops/op_context.hpp"

namespace vkdps::ops {

// `pixels`: count RGBA8 pixels, 4 bytes each (as uint32 elements of the span);
// `planes`: 3 x count floats.
void record_unpack_rgba8(OpContext& ctx, DeviceSpan pixels, DeviceSpan planes, size_t count);

// Host side: RGB8 (3 bytes a pixel) to RGBA8 words for upload, alpha 255.
std::vector<uint32_t> pack_rgba8(const uint8_t* rgb, size_t count);

}  // namespace vkdps::ops
