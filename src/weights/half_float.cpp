#include "weights/half_float.hpp"

#include <bit>
#include <cmath>

namespace vkdps {

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t{h & 0x8000u} << 16;
  const uint32_t exponent = (h >> 10) & 0x1Fu;
  const uint32_t mantissa = h & 0x3FFu;
  if (exponent == 0) {
    // Zero or subnormal: mantissa * 2^-24, exact in binary32.
    const float magnitude = std::ldexp(static_cast<float>(mantissa), -24);
    return sign ? -magnitude : magnitude;
  }
  if (exponent == 0x1F) return std::bit_cast<float>(sign | 0x7F800000u | (mantissa << 13));
  return std::bit_cast<float>(sign | ((exponent + 112) << 23) | (mantissa << 13));
}

uint16_t float_to_half(float value) {
  const uint32_t bits = std::bit_cast<uint32_t>(value);
  const auto sign = static_cast<uint16_t>((bits >> 16) & 0x8000u);
  const uint32_t magnitude = bits & 0x7FFFFFFFu;
  if (magnitude >= 0x7F800000u) {  // inf stays inf, NaN stays a (quiet) NaN
    return static_cast<uint16_t>(sign | 0x7C00u | (magnitude > 0x7F800000u ? 0x200u : 0u));
  }
  if (magnitude >= 0x477FF000u) return static_cast<uint16_t>(sign | 0x7C00u);  // >= 65520: inf
  const uint32_t exponent = magnitude >> 23;
  if (exponent >= 113) {  // normal in binary16 (>= 2^-14)
    const uint32_t mantissa = magnitude & 0x7FFFFFu;
    uint32_t half = ((exponent - 112) << 10) | (mantissa >> 13);
    const uint32_t dropped = mantissa & 0x1FFFu;
    // A carry out of the mantissa correctly bumps the exponent.
    if (dropped > 0x1000u || (dropped == 0x1000u && (half & 1u))) ++half;
    return static_cast<uint16_t>(sign | half);
  }
  // Subnormal (or zero) in binary16: count units of 2^-24.
  const uint32_t shift = 126 - exponent;  // >= 14
  if (shift >= 25) return sign;           // below half of the smallest subnormal
  const uint32_t mantissa = (magnitude & 0x7FFFFFu) | 0x800000u;
  uint32_t half = mantissa >> shift;
  const uint32_t dropped = mantissa & ((1u << shift) - 1);
  const uint32_t halfway = 1u << (shift - 1);
  if (dropped > halfway || (dropped == halfway && (half & 1u))) ++half;
  return static_cast<uint16_t>(sign | half);
}

uint16_t double_to_half(double value) {
  const uint64_t bits = std::bit_cast<uint64_t>(value);
  const auto sign = static_cast<uint16_t>((bits >> 48) & 0x8000u);
  const uint64_t magnitude = bits & 0x7FFFFFFFFFFFFFFFull;
  if (magnitude >= 0x7FF0000000000000ull) {
    return static_cast<uint16_t>(sign | 0x7C00u | (magnitude > 0x7FF0000000000000ull ? 0x200u : 0u));
  }
  if (magnitude >= 0x40EFFE0000000000ull) return static_cast<uint16_t>(sign | 0x7C00u);  // >= 65520: inf
  const auto exponent = static_cast<int>(magnitude >> 52) - 1023;
  const uint64_t mantissa = magnitude & 0xFFFFFFFFFFFFFull;
  if (exponent >= -14) {  // normal in binary16
    uint64_t half = (static_cast<uint64_t>(exponent + 15) << 10) | (mantissa >> 42);
    const uint64_t dropped = mantissa & ((uint64_t{1} << 42) - 1);
    const uint64_t halfway = uint64_t{1} << 41;
    if (dropped > halfway || (dropped == halfway && (half & 1u))) ++half;
    return static_cast<uint16_t>(sign | half);
  }
  // Subnormal (or zero) in binary16: units of 2^-24 are mantissa >> (28 - exponent).
  if (magnitude >> 52 == 0) return sign;                    // double subnormals are far below 2^-25
  const auto shift = static_cast<unsigned>(28 - exponent);  // >= 43
  if (shift >= 54) return sign;                             // below half of the smallest subnormal
  const uint64_t full = mantissa | (uint64_t{1} << 52);
  uint64_t half = full >> shift;
  const uint64_t dropped = full & ((uint64_t{1} << shift) - 1);
  const uint64_t halfway = uint64_t{1} << (shift - 1);
  if (dropped > halfway || (dropped == halfway && (half & 1u))) ++half;
  return static_cast<uint16_t>(sign | half);
}

}  // namespace vkdps
