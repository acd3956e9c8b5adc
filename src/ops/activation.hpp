// The activation a conv applies after its epilogue, as the conv shaders and
// the CPU reference both read it (the values are the shaders' push constant).
#pragma once

#include <cstdint>

namespace vkdps::ops {

enum class Activation : uint32_t { None = 0, ReLU = 1, LeakyReLU = 2 };  // LeakyReLU slope 0.1

}  // namespace vkdps::ops
