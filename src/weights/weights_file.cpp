// Implements weights/FORMAT.md. Parsing follows that document's "Reading
// order" so that no field is trusted before the bytes it points at are known
// to exist and the checksum covering it has matched.
#include "weights/weights_file.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <iterator>
#include <limits>
#include <numeric>
#include <string_view>
#include <unordered_set>

#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "util/text.hpp"
#include "vkdps/error.hpp"
#include "vkdps/defaults.hpp"
#include "weights/bytes.hpp"
#include "weights/half_float.hpp"

namespace vkdps {
namespace {

constexpr std::array<uint8_t, 8> kMagic = {'V', 'K', 'D', 'P', 'S', 'W', 'T', '\0'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kFlagBnFolded = 1u << 0;
// The fixed header's fields (weights/FORMAT.md, "Header"): byte offsets, read
// by parse() and written by serialize().
namespace field {
constexpr size_t kMagic = 0;
constexpr size_t kVersion = 8;
constexpr size_t kFlags = 12;
constexpr size_t kArchitecture = 16;  // kArchitectureBytes of NUL-padded ASCII
constexpr size_t kLabels = 32;
constexpr size_t kMinDepth = 36;
constexpr size_t kFeatureChannels = 40;
constexpr size_t kTensorCount = 44;
constexpr size_t kTableSize = 48;
constexpr size_t kDataOffset = 56;
constexpr size_t kDataSize = 64;
constexpr size_t kDataCrc = 72;
constexpr size_t kHeaderCrc = 76;
}  // namespace field
constexpr size_t kHeaderSize = 80;
constexpr size_t kArchitectureBytes = 16;
constexpr uint64_t kAlignment = 64;
constexpr uint32_t kMaxTensors = 65536;
constexpr uint64_t kMaxTableSize = uint64_t{16} << 20;
constexpr size_t kMaxNameBytes = 256;
constexpr size_t kMaxRank = 8;
constexpr uint64_t kMaxDim = (uint64_t{1} << 31) - 1;
// DPSNet's file is 17 MB; the cap only keeps a bogus path from exhausting memory.
constexpr uint64_t kMaxFileBytes = uint64_t{1} << 30;

enum DType : uint8_t { kDTypeF32 = 0, kDTypeF16 = 1 };

using bytes::append_u16;
using bytes::append_u64;
using bytes::append_u8;
using bytes::Crc32;
using bytes::read_u16;
using bytes::read_u32;
using bytes::read_u64;
using bytes::store_u16;
using bytes::store_u32;
using bytes::store_u64;

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, file + ": " + what);
}

[[noreturn]] void fail_argument(const std::string& what) {
  throw Error(ErrorCode::InvalidArgument, "cannot serialize weights: " + what);
}

// --- Checked arithmetic ---------------------------------------------------

bool checked_mul(uint64_t a, uint64_t b, uint64_t& out) {
  if (a != 0 && b > std::numeric_limits<uint64_t>::max() / a) return false;
  out = a * b;
  return true;
}

uint64_t align_up(uint64_t value) { return (value + kAlignment - 1) / kAlignment * kAlignment; }

// --- Names and messages ---------------------------------------------------

// Well-formed UTF-8 (RFC 3629) without control characters below U+0020.
bool is_valid_name(std::string_view name) {
  size_t i = 0;
  while (i < name.size()) {
    const auto lead = static_cast<unsigned char>(name[i]);
    if (lead < 0x80) {
      if (lead < 0x20) return false;
      ++i;
      continue;
    }
    // Lead byte mask and pattern, sequence length, and the smallest code point
    // that needs this length (anything smaller is an overlong encoding).
    struct Form {
      unsigned char mask;
      unsigned char pattern;
      size_t length;
      uint32_t smallest;
    };
    static constexpr Form kForms[] = {{0xE0, 0xC0, 2, 0x80}, {0xF0, 0xE0, 3, 0x800}, {0xF8, 0xF0, 4, 0x10000}};
    const Form* form = std::find_if(std::begin(kForms), std::end(kForms),
                                    [lead](const Form& f) { return (lead & f.mask) == f.pattern; });
    if (form == std::end(kForms)) return false;
    const size_t length = form->length;
    uint32_t code_point = lead & static_cast<unsigned char>(~form->mask);
    if (name.size() - i < length) return false;
    for (size_t k = 1; k < length; ++k) {
      const auto next = static_cast<unsigned char>(name[i + k]);
      if ((next & 0xC0u) != 0x80u) return false;
      code_point = (code_point << 6) | (next & 0x3Fu);
    }
    if (code_point < form->smallest || code_point > 0x10FFFF) return false;
    if (code_point >= 0xD800 && code_point <= 0xDFFF) return false;
    i += length;
  }
  return true;
}

std::string hex32(uint32_t value) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out = "0x";
  for (int shift = 28; shift >= 0; shift -= 4) out += kHex[(value >> shift) & 0xFu];
  return out;
}

// --- Parsing --------------------------------------------------------------

struct TableEntry {
  std::string name;
  uint8_t dtype;
  std::vector<int64_t> shape;
  uint64_t element_count;
  uint64_t offset;  // relative to the data region
  uint64_t byte_size;
};

// The `rank` dimensions at `pos`, each in 1..kMaxDim, into entry.shape and
// their product into entry.element_count; advances `pos` past them.
void read_shape(const uint8_t* base, size_t& pos, uint8_t rank, const std::string& tensor, const std::string& file,
                TableEntry& entry) {
  entry.element_count = 1;
  for (uint8_t d = 0; d < rank; ++d) {
    const uint64_t dim = read_u64(base + pos);
    pos += 8;
    if (dim == 0 || dim > kMaxDim) {
      fail(file, tensor + ": dimension " + std::to_string(d) + " is " + std::to_string(dim) + ", not in 1.." +
                     std::to_string(kMaxDim));
    }
    entry.shape.push_back(static_cast<int64_t>(dim));
    if (!checked_mul(entry.element_count, dim, entry.element_count)) {
      fail(file, tensor + ": shape " + shape_text(entry.shape) + " overflows the element count");
    }
  }
}

// The entry's byte size matches its shape and dtype, and its data lies
// aligned inside the data region.
void check_data_range(const TableEntry& entry, const std::string& tensor, uint64_t data_size, const std::string& file) {
  const uint64_t element_bytes = entry.dtype == kDTypeF32 ? 4 : 2;
  uint64_t expected_bytes = 0;
  if (!checked_mul(entry.element_count, element_bytes, expected_bytes) || entry.byte_size != expected_bytes) {
    fail(file, tensor + ": byte size " + std::to_string(entry.byte_size) + " does not match shape " +
                   shape_text(entry.shape) + " of " + (entry.dtype == kDTypeF32 ? "f32" : "f16"));
  }
  if (entry.offset % kAlignment != 0) {
    fail(file, tensor + ": data offset " + std::to_string(entry.offset) + " is not a multiple of 64");
  }
  if (entry.byte_size > data_size || entry.offset > data_size - entry.byte_size) {
    fail(file, tensor + ": " + std::to_string(entry.byte_size) + " bytes at data offset " +
                   std::to_string(entry.offset) + " lie outside the " + std::to_string(data_size) +
                   "-byte data region");
  }
}

// Reads one table entry at `pos`, never past `table_end`; checks everything
// that can be checked without looking at other entries.
TableEntry parse_entry(const uint8_t* base, size_t& pos, size_t table_end, uint32_t index, uint64_t data_size,
                       const std::string& file) {
  const std::string where = "tensor table entry " + std::to_string(index);
  auto need = [&](size_t bytes, const char* field) {
    if (table_end - pos < bytes) fail(file, where + " is truncated (" + field + ")");
  };
  TableEntry entry;
  need(2, "name length");
  const uint16_t name_length = read_u16(base + pos);
  pos += 2;
  if (name_length == 0 || name_length > kMaxNameBytes) {
    fail(file,
         where + ": name length " + std::to_string(name_length) + " is not in 1.." + std::to_string(kMaxNameBytes));
  }
  need(name_length, "name");
  entry.name.assign(reinterpret_cast<const char*>(base + pos), name_length);
  pos += name_length;
  if (!is_valid_name(entry.name)) {
    fail(file, where + ": name \"" + printable(entry.name) + "\" is not valid UTF-8 or contains control characters");
  }
  const std::string tensor = "tensor '" + entry.name + "'";
  need(2, "dtype and rank");
  entry.dtype = base[pos];
  const uint8_t rank = base[pos + 1];
  pos += 2;
  if (entry.dtype != kDTypeF32 && entry.dtype != kDTypeF16) {
    fail(file, tensor + ": unknown dtype code " + std::to_string(entry.dtype) + " (0 = f32, 1 = f16)");
  }
  if (rank == 0 || rank > kMaxRank) {
    fail(file, tensor + ": rank " + std::to_string(rank) + " is not in 1.." + std::to_string(kMaxRank));
  }
  need(size_t{8} * rank + 16, "shape, offset and size");
  read_shape(base, pos, rank, tensor, file, entry);
  entry.offset = read_u64(base + pos);
  entry.byte_size = read_u64(base + pos + 8);
  pos += 16;
  check_data_range(entry, tensor, data_size, file);
  return entry;
}

// The fixed header's fields as stored, before any of them is trusted.
struct StoredHeader {
  uint32_t flags;
  uint32_t labels;
  float min_depth;
  uint32_t feature_channels;
  uint32_t tensor_count;
  uint64_t table_size;
  uint64_t data_offset;
  uint64_t data_size;
  uint32_t data_crc;
  uint32_t header_crc;
};

// Reading order 1: the fixed header is present, with the right magic and version.
StoredHeader read_fixed_header(const uint8_t* base, uint64_t file_size, const std::string& file) {
  if (file_size < kHeaderSize) {
    fail(file, "truncated: " + std::to_string(file_size) + " bytes is shorter than the " + std::to_string(kHeaderSize) +
                   "-byte header");
  }
  if (!std::equal(kMagic.begin(), kMagic.end(), base + field::kMagic)) {
    fail(file, "not a vkdps weights file (wrong magic) nor a PyTorch checkpoint");
  }
  const uint32_t version = read_u32(base + field::kVersion);
  if (version != kVersion) {
    fail(file, "unsupported format version " + std::to_string(version) + " (this build reads " +
                   std::to_string(kVersion) + ")");
  }
  StoredHeader header;
  header.flags = read_u32(base + field::kFlags);
  header.labels = read_u32(base + field::kLabels);
  header.min_depth = std::bit_cast<float>(read_u32(base + field::kMinDepth));
  header.feature_channels = read_u32(base + field::kFeatureChannels);
  header.tensor_count = read_u32(base + field::kTensorCount);
  header.table_size = read_u64(base + field::kTableSize);
  header.data_offset = read_u64(base + field::kDataOffset);
  header.data_size = read_u64(base + field::kDataSize);
  header.data_crc = read_u32(base + field::kDataCrc);
  header.header_crc = read_u32(base + field::kHeaderCrc);
  return header;
}

// Reading order 2 to 4: the region the header checksum covers exists, header
// and table match that checksum, and the data region is exactly the rest of
// the file.
void check_regions(const uint8_t* base, uint64_t file_size, const StoredHeader& header, const std::string& file) {
  if (header.table_size > kMaxTableSize) {
    fail(file, "tensor table size " + std::to_string(header.table_size) + " exceeds the 16 MiB limit");
  }
  if (header.data_offset % kAlignment != 0 || header.data_offset < kHeaderSize + header.table_size) {
    fail(file, "data offset " + std::to_string(header.data_offset) +
                   " is not a multiple of 64 at or after the end of the tensor table (byte " +
                   std::to_string(kHeaderSize + header.table_size) + ")");
  }
  if (file_size < header.data_offset) {
    fail(file, "truncated: " + std::to_string(file_size) + " bytes, but the tensor table runs to byte " +
                   std::to_string(header.data_offset));
  }
  Crc32 header_check;
  header_check.update(base, field::kHeaderCrc);
  header_check.update(base + kHeaderSize, header.data_offset - kHeaderSize);
  if (header_check.value() != header.header_crc) {
    fail(file, "header checksum mismatch (stored " + hex32(header.header_crc) + ", computed " +
                   hex32(header_check.value()) + "): the header or tensor table is corrupt");
  }
  const uint64_t available = file_size - header.data_offset;
  if (header.data_size > available) {
    fail(file, "truncated: the data region needs " + std::to_string(header.data_size) + " bytes at offset " +
                   std::to_string(header.data_offset) + " but the file has only " + std::to_string(available) +
                   " after it");
  }
  if (header.data_size < available) {
    fail(file, std::to_string(available - header.data_size) + " unexpected bytes after the data region");
  }
}

// The architecture field: a name of printable ASCII, NUL-padded to its full width.
std::string read_architecture(const uint8_t* base, const std::string& file) {
  const auto* architecture = reinterpret_cast<const char*>(base + field::kArchitecture);
  const size_t architecture_length = std::find(architecture, architecture + kArchitectureBytes, '\0') - architecture;
  const bool padded =
      architecture_length < kArchitectureBytes &&
      std::all_of(architecture + architecture_length, architecture + kArchitectureBytes, [](char c) { return c == 0; });
  const bool printable_ascii =
      std::all_of(architecture, architecture + architecture_length, [](char c) { return c >= 0x20 && c < 0x7F; });
  if (architecture_length == 0 || !padded || !printable_ascii) {
    fail(file, "architecture field is not a NUL-padded ASCII name");
  }
  return std::string(architecture, architecture_length);
}

// Reading order 5: the header's own fields, now that the checksum has matched.
WeightsHeader check_header_fields(const uint8_t* base, const StoredHeader& header, const std::string& file) {
  if (header.flags & ~kFlagBnFolded) fail(file, "unknown header flags " + hex32(header.flags & ~kFlagBnFolded));
  if (!(header.flags & kFlagBnFolded)) {
    fail(file,
         "BatchNorm is not folded into the weights; convert the checkpoint with "
         "vkdps convert");
  }
  WeightsHeader result;
  result.architecture = read_architecture(base, file);
  constexpr uint32_t kMaxInt = std::numeric_limits<int>::max();
  if (header.labels == 0 || header.labels > kMaxInt) {
    fail(file, "default label count " + std::to_string(header.labels) + " is out of range");
  }
  if (!std::isfinite(header.min_depth) || header.min_depth <= 0) {
    fail(file, "default minimum depth " + std::to_string(header.min_depth) + " is not a positive number");
  }
  if (header.feature_channels == 0 || header.feature_channels > kMaxInt) {
    fail(file, "feature channel count " + std::to_string(header.feature_channels) + " is out of range");
  }
  result.feature_channels = static_cast<int>(header.feature_channels);
  if (header.tensor_count > kMaxTensors) {
    fail(file, "tensor count " + std::to_string(header.tensor_count) + " exceeds the limit of " +
                   std::to_string(kMaxTensors));
  }
  return result;
}

struct TensorTable {
  std::vector<TableEntry> entries;
  std::unordered_map<std::string, size_t> index;  // name -> position in entries
};

// No two tensors share bytes of the data region.
void check_no_overlap(const std::vector<TableEntry>& entries, const std::string& file) {
  std::vector<size_t> by_offset(entries.size());
  std::iota(by_offset.begin(), by_offset.end(), size_t{0});
  std::sort(by_offset.begin(), by_offset.end(),
            [&](size_t a, size_t b) { return entries[a].offset < entries[b].offset; });
  for (size_t i = 1; i < by_offset.size(); ++i) {
    const TableEntry& previous = entries[by_offset[i - 1]];
    const TableEntry& current = entries[by_offset[i]];
    // Both lie inside the data region, so the sum cannot overflow.
    if (previous.offset + previous.byte_size > current.offset) {
      fail(file, "tensors '" + previous.name + "' and '" + current.name + "' overlap in the data region");
    }
  }
}

// Reading order 6: the tensor table, its entries filling it exactly, names
// unique and data ranges disjoint.
TensorTable read_tensor_table(const uint8_t* base, const StoredHeader& header, const std::string& file) {
  TensorTable table;
  table.entries.reserve(header.tensor_count);
  size_t pos = kHeaderSize;
  const size_t table_end = kHeaderSize + static_cast<size_t>(header.table_size);
  for (uint32_t i = 0; i < header.tensor_count; ++i) {
    table.entries.push_back(parse_entry(base, pos, table_end, i, header.data_size, file));
    const bool inserted = table.index.emplace(table.entries.back().name, i).second;
    if (!inserted) fail(file, "duplicate tensor name '" + table.entries.back().name + "'");
  }
  if (pos != table_end) {
    fail(file, "tensor table has " + std::to_string(table_end - pos) + " unused bytes after its last entry");
  }
  check_no_overlap(table.entries, file);
  return table;
}

// Reading order 7: the data region matches its checksum, then each tensor is
// decoded to float. Moves the names and shapes out of `entries`.
std::vector<WeightTensor> decode_tensors(const uint8_t* data, const StoredHeader& header,
                                         std::vector<TableEntry>& entries, const std::string& file) {
  Crc32 data_check;
  data_check.update(data, static_cast<size_t>(header.data_size));
  if (data_check.value() != header.data_crc) {
    fail(file, "data checksum mismatch (stored " + hex32(header.data_crc) + ", computed " + hex32(data_check.value()) +
                   "): the tensor data is corrupt");
  }
  std::vector<WeightTensor> tensors;
  tensors.reserve(entries.size());
  for (TableEntry& entry : entries) {
    WeightTensor tensor{std::move(entry.name), std::move(entry.shape), {}};
    tensor.values.resize(static_cast<size_t>(entry.element_count));
    const uint8_t* source = data + entry.offset;
    if (entry.dtype == kDTypeF32) {
      for (float& value : tensor.values) {
        value = std::bit_cast<float>(read_u32(source));
        source += 4;
      }
    } else {
      for (float& value : tensor.values) {
        value = half_to_float(read_u16(source));
        source += 2;
      }
    }
    tensors.push_back(std::move(tensor));
  }
  return tensors;
}

// --- Writing --------------------------------------------------------------

void check_serializable_header(const WeightsHeader& header, size_t tensor_count) {
  const std::string& architecture = header.architecture;
  if (architecture.empty() || architecture.size() >= kArchitectureBytes ||
      !std::all_of(architecture.begin(), architecture.end(), [](char c) { return c >= 0x20 && c < 0x7F; })) {
    fail_argument("architecture must be 1 to 15 printable ASCII characters");
  }
  if (header.feature_channels < 1) fail_argument("the feature channel count must be positive");
  if (tensor_count > kMaxTensors) fail_argument("more than 65536 tensors");
}

// The number of values `tensor`'s shape holds, after checking that the format
// can store the shape and that the tensor has that many values.
uint64_t checked_value_count(const WeightTensor& tensor, const std::string& what) {
  if (tensor.shape.empty() || tensor.shape.size() > kMaxRank) fail_argument(what + ": rank not in 1..8");
  uint64_t count = 1;
  for (const int64_t dim : tensor.shape) {
    if (dim < 1 || static_cast<uint64_t>(dim) > kMaxDim) fail_argument(what + ": dimension out of range");
    if (!checked_mul(count, static_cast<uint64_t>(dim), count)) fail_argument(what + ": shape too large");
  }
  if (count != tensor.values.size()) {
    fail_argument(what + ": shape " + shape_text(tensor.shape) + " needs " + std::to_string(count) + " values, got " +
                  std::to_string(tensor.values.size()));
  }
  return count;
}

struct EncodedTable {
  std::vector<uint8_t> bytes;
  std::vector<uint64_t> offsets;  // each tensor's, relative to the data region
  uint64_t data_end = 0;          // end of the last tensor's values
};

// The tensor table, each tensor's values placed at the next 64-byte boundary
// of the data region.
EncodedTable encode_table(const std::vector<WeightTensor>& tensors, bool fp16) {
  const uint64_t element_bytes = fp16 ? 2 : 4;
  EncodedTable table;
  std::unordered_set<std::string> names;
  for (const WeightTensor& tensor : tensors) {
    const std::string what = "tensor '" + printable(tensor.name) + "'";
    if (tensor.name.empty() || tensor.name.size() > kMaxNameBytes || !is_valid_name(tensor.name)) {
      fail_argument(what + ": name must be 1 to 256 bytes of UTF-8 without control characters");
    }
    if (!names.insert(tensor.name).second) fail_argument(what + " appears twice");
    const uint64_t count = checked_value_count(tensor, what);
    append_u16(table.bytes, static_cast<uint16_t>(tensor.name.size()));
    table.bytes.insert(table.bytes.end(), tensor.name.begin(), tensor.name.end());
    append_u8(table.bytes, fp16 ? kDTypeF16 : kDTypeF32);
    append_u8(table.bytes, static_cast<uint8_t>(tensor.shape.size()));
    for (const int64_t dim : tensor.shape) append_u64(table.bytes, static_cast<uint64_t>(dim));
    const uint64_t offset = align_up(table.data_end);
    append_u64(table.bytes, offset);
    append_u64(table.bytes, count * element_bytes);
    table.offsets.push_back(offset);
    table.data_end = offset + count * element_bytes;
  }
  if (table.bytes.size() > kMaxTableSize) fail_argument("tensor table exceeds 16 MiB");
  return table;
}

// Every header field except the two checksums.
void store_header_fields(std::vector<uint8_t>& out, const WeightsHeader& header, size_t tensor_count,
                         uint64_t table_size, uint64_t data_offset, uint64_t data_size) {
  std::copy(kMagic.begin(), kMagic.end(), out.begin() + field::kMagic);
  store_u32(&out[field::kVersion], kVersion);
  store_u32(&out[field::kFlags], kFlagBnFolded);
  std::copy(header.architecture.begin(), header.architecture.end(), out.begin() + field::kArchitecture);
  store_u32(&out[field::kLabels], static_cast<uint32_t>(vkdps::kDefaultLabels));
  store_u32(&out[field::kMinDepth], std::bit_cast<uint32_t>(vkdps::kDefaultMinDepth));
  store_u32(&out[field::kFeatureChannels], static_cast<uint32_t>(header.feature_channels));
  store_u32(&out[field::kTensorCount], static_cast<uint32_t>(tensor_count));
  store_u64(&out[field::kTableSize], table_size);
  store_u64(&out[field::kDataOffset], data_offset);
  store_u64(&out[field::kDataSize], data_size);
}

void store_values(uint8_t* data, const std::vector<WeightTensor>& tensors, const std::vector<uint64_t>& offsets,
                  bool fp16) {
  for (size_t t = 0; t < tensors.size(); ++t) {
    uint8_t* target = data + offsets[t];
    for (const float value : tensors[t].values) {
      if (fp16) {
        store_u16(target, float_to_half(value));
        target += 2;
      } else {
        store_u32(target, std::bit_cast<uint32_t>(value));
        target += 4;
      }
    }
  }
}

// The data checksum, then the header checksum, which covers the header before
// its own field and the whole tensor table.
void store_checksums(std::vector<uint8_t>& out, uint64_t data_offset, uint64_t data_size) {
  Crc32 data_check;
  data_check.update(out.data() + data_offset, static_cast<size_t>(data_size));
  store_u32(&out[field::kDataCrc], data_check.value());
  Crc32 header_check;
  header_check.update(out.data(), field::kHeaderCrc);
  header_check.update(out.data() + kHeaderSize, static_cast<size_t>(data_offset - kHeaderSize));
  store_u32(&out[field::kHeaderCrc], header_check.value());
}

}  // namespace

const WeightTensor& WeightsFile::tensor(const std::string& name) const {
  const auto it = index_.find(name);
  if (it == index_.end()) {
    throw Error(ErrorCode::InvalidInput, "weights have no tensor named '" + name + "'");
  }
  return tensors_[it->second];
}

WeightsFile WeightsFile::load(const std::string& path) {
  return parse(read_file_bounded(path, kMaxFileBytes, "a weights file"), path);
}

WeightsFile WeightsFile::parse(const std::vector<uint8_t>& bytes, const std::string& file) {
  const uint8_t* base = bytes.data();
  const StoredHeader stored = read_fixed_header(base, bytes.size(), file);
  check_regions(base, bytes.size(), stored, file);
  WeightsFile result;
  result.header_ = check_header_fields(base, stored, file);
  TensorTable table = read_tensor_table(base, stored, file);
  result.tensors_ = decode_tensors(base + stored.data_offset, stored, table.entries, file);
  result.index_ = std::move(table.index);
  return result;
}

std::vector<uint8_t> WeightsFile::serialize(const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                                            bool fp16) {
  check_serializable_header(header, tensors.size());
  const EncodedTable table = encode_table(tensors, fp16);
  const uint64_t data_offset = align_up(kHeaderSize + table.bytes.size());
  const uint64_t data_size = align_up(table.data_end);
  std::vector<uint8_t> out(static_cast<size_t>(data_offset + data_size), 0);
  store_header_fields(out, header, tensors.size(), table.bytes.size(), data_offset, data_size);
  std::copy(table.bytes.begin(), table.bytes.end(), out.begin() + kHeaderSize);
  store_values(out.data() + data_offset, tensors, table.offsets, fp16);
  store_checksums(out, data_offset, data_size);
  return out;
}

void WeightsFile::save(const std::string& path, const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                       bool fp16) {
  write_file_atomically(path, serialize(header, tensors, fp16));
}

}  // namespace vkdps
