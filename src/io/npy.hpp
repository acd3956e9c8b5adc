// A small reader and writer for NumPy .npy files (format versions 1.0 and
// 2.0, C order), enough to exchange depth maps and reference tensors with the
// Python side.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdps {

struct NpyArray {
  std::string dtype;           // "<f4", "<f8", "|u1" or "<u2"
  std::vector<size_t> shape;   // outermost first; empty for a 0-d array (one element)
  std::vector<uint8_t> bytes;  // element data as in the file: little-endian, C order
};

// Throws vkdps::Error(InvalidInput, "<path>: <what is wrong>") for unreadable
// files, bad magic or header, Fortran order, unsupported dtypes and data that
// is shorter or longer than the shape says, and for data beyond kMaxNpyDataBytes (a
// sparse file can claim any size), before it allocates.
inline constexpr uint64_t kMaxNpyDataBytes = uint64_t{1} << 30;
NpyArray read_npy(const std::string& path);

// Element values converted from any supported dtype. Throw InvalidArgument for
// an unsupported dtype or bytes that do not match the shape.
std::vector<float> npy_as_float(const NpyArray& array);
std::vector<double> npy_as_double(const NpyArray& array);

// Writes a "<f4" C-order array (version 1.0 header) to a temporary file next
// to `path`, then renames it over `path`. Throws vkdps::Error(Io) on failure.
void write_npy_f32(const std::string& path, const std::vector<size_t>& shape, const float* data);

}  // namespace vkdps
