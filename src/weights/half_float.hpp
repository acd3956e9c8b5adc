// IEEE 754 binary16 conversions shared by the weights file and the checkpoint
// reader. Rounding matches numpy's astype(float16), so the C++ converter and
// weights/convert_checkpoint.py write identical files.
#pragma once

#include <cstdint>

namespace vkdps {

// Exact: every binary16 value is a binary32 value.
float half_to_float(uint16_t h);
// Round to nearest, ties to even; overflow gives inf, NaN stays a quiet NaN.
uint16_t float_to_half(float value);
// Rounds the double directly (as numpy does from float64), not through float,
// which would round twice and differ in rare ties.
uint16_t double_to_half(double value);

}  // namespace vkdps
