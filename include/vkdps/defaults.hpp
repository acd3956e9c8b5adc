// vkdps: the defaults of a depth request, shared by every layer. A header of its
// own so that the ops and the weights file can use them without the public API
// (vkdps.hpp, which brings in vulkan.h and the estimator).
#pragma once

namespace vkdps {

// The released DPSNet model was trained with 64 depth labels and a minimum
// depth of 0.5 m: the defaults of a request (and of the CLI).
constexpr int kDefaultLabels = 64;
constexpr float kDefaultMinDepth = 0.5f;

}  // namespace vkdps
