// WeightsFile::parse on arbitrary bytes, then validate_dpsnet_weights on
// whatever it accepts.
//
// Almost every mutation breaks one of the file's two CRC-32s, which parse
// checks before it trusts the tensor table, so on its own the fuzzer would
// rarely get past the checksums. Each input is therefore parsed twice: as
// given, and with both checksums recomputed (weights/FORMAT.md, "Fixed
// header") whenever the header's data offset and size lie inside the input.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "net/dpsnet_weights.hpp"
#include "vkdps/error.hpp"
#include "weights/weights_file.hpp"

namespace {

constexpr size_t kHeaderSize = 80;
constexpr size_t kDataOffsetField = 56;
constexpr size_t kDataSizeField = 64;
constexpr size_t kDataCrcField = 72;
constexpr size_t kHeaderCrcField = 76;

// CRC-32 (zlib), bitwise: written apart from the reader's table-driven one on
// purpose, so the harness does not share a bug with the code under test.
uint32_t crc32_update(uint32_t crc, const uint8_t* data, size_t size) {
  for (size_t i = 0; i < size; ++i) {
    crc ^= data[i];
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc;
}

uint64_t load_u64(const std::vector<uint8_t>& bytes, size_t at) {
  uint64_t value = 0;
  for (int i = 0; i < 8; ++i) value |= uint64_t{bytes[at + i]} << (8 * i);
  return value;
}

void store_u32(std::vector<uint8_t>& bytes, size_t at, uint32_t value) {
  for (int i = 0; i < 4; ++i) bytes[at + i] = static_cast<uint8_t>(value >> (8 * i));
}

// Rewrites both checksums so they match the rest of `bytes`; false when the
// header's regions do not lie inside the input, so there is nothing to fix.
bool fix_checksums(std::vector<uint8_t>& bytes) {
  if (bytes.size() < kHeaderSize) return false;
  const uint64_t data_offset = load_u64(bytes, kDataOffsetField);
  const uint64_t data_size = load_u64(bytes, kDataSizeField);
  if (data_offset < kHeaderSize || data_offset > bytes.size() || data_size > bytes.size() - data_offset) {
    return false;
  }
  const uint32_t data_crc = ~crc32_update(~0u, bytes.data() + data_offset, data_size);
  store_u32(bytes, kDataCrcField, data_crc);
  uint32_t header_crc = crc32_update(~0u, bytes.data(), kHeaderCrcField);
  header_crc = ~crc32_update(header_crc, bytes.data() + kHeaderSize, data_offset - kHeaderSize);
  store_u32(bytes, kHeaderCrcField, header_crc);
  return true;
}

void parse_and_validate(const std::vector<uint8_t>& bytes) {
  try {
    const vkdps::WeightsFile file = vkdps::WeightsFile::parse(bytes, "fuzz input");
    vkdps::net::validate_dpsnet_weights(file, "fuzz input");
  } catch (const vkdps::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<uint8_t> bytes(data, data + size);
  parse_and_validate(bytes);
  if (fix_checksums(bytes)) parse_and_validate(bytes);
  return 0;
}
