// The classic plane sweep (net/classic_stereo.hpp) on the CPU, built from the
// reference ops: the oracle its Vulkan forward is checked against. The host
// preparation (grey levels, downscaled intrinsics) is the forward's own; every
// device stage is recomputed here.
#pragma once

#include <vector>

#include "net/classic_stereo.hpp"
#include "net/dpsnet_input.hpp"

namespace vkdps::reference {

// H x W depth, as ClassicStereo::run returns it.
std::vector<float> classic_forward(const net::DpsnetInput& input, const net::ClassicOptions& options = {});

}  // namespace vkdps::reference
