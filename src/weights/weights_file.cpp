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

#include "io/atomic_file.hpp"
#include "io/bounded_file.hpp"
#include "util/printable.hpp"
#include "weights/half_float.hpp"
#include "vkdps/error.hpp"

namespace vkdps {
namespace {

constexpr std::array<uint8_t, 8> kMagic = {'V', 'K', 'D', 'P', 'S', 'W', 'T', '\0'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kFlagBnFolded = 1u << 0;
constexpr size_t kHeaderSize = 80;
constexpr size_t kArchitectureOffset = 16;
constexpr size_t kArchitectureBytes = 16;
constexpr size_t kHeaderCrcOffset = 76;
constexpr uint64_t kAlignment = 64;
constexpr uint32_t kMaxTensors = 65536;
constexpr uint64_t kMaxTableSize = uint64_t{16} << 20;
constexpr size_t kMaxNameBytes = 256;
constexpr size_t kMaxRank = 8;
constexpr uint64_t kMaxDim = (uint64_t{1} << 31) - 1;
// DPSNet's file is 17 MB; the cap only keeps a bogus path from exhausting memory.
constexpr uint64_t kMaxFileBytes = uint64_t{1} << 30;

enum DType : uint8_t { kDTypeF32 = 0, kDTypeF16 = 1 };

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, file + ": " + what);
}

[[noreturn]] void fail_argument(const std::string& what) {
  throw Error(ErrorCode::InvalidArgument, "cannot serialize weights: " + what);
}

// --- CRC-32 (zlib / ISO-HDLC), table driven -------------------------------

constexpr std::array<uint32_t, 256> make_crc_table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t crc = i;
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    table[i] = crc;
  }
  return table;
}

constexpr std::array<uint32_t, 256> kCrcTable = make_crc_table();

class Crc32 {
 public:
  void update(const uint8_t* data, size_t size) {
    for (size_t i = 0; i < size; ++i) state_ = (state_ >> 8) ^ kCrcTable[(state_ ^ data[i]) & 0xFFu];
  }
  uint32_t value() const { return state_ ^ 0xFFFFFFFFu; }

 private:
  uint32_t state_ = 0xFFFFFFFFu;
};

// --- Little-endian encoding, independent of the host's byte order ---------

uint16_t read_u16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

uint32_t read_u32(const uint8_t* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}

uint64_t read_u64(const uint8_t* p) { return uint64_t{read_u32(p)} | (uint64_t{read_u32(p + 4)} << 32); }

void store_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}

void store_u64(uint8_t* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}

void append_u8(std::vector<uint8_t>& out, uint8_t v) { out.push_back(v); }

void append_u16(std::vector<uint8_t>& out, uint16_t v) {
  out.push_back(static_cast<uint8_t>(v));
  out.push_back(static_cast<uint8_t>(v >> 8));
}

void append_u64(std::vector<uint8_t>& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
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

template <typename Int>
std::string shape_string(const std::vector<Int>& shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) out += ", ";
    out += std::to_string(shape[i]);
  }
  return out + "]";
}

std::string count_of(size_t count, const std::string& noun) {
  return std::to_string(count) + " " + noun + (count == 1 ? "" : "s");
}

// "a, b, c" for the first few items, so a message stays readable when a
// file is entirely wrong.
std::string first_few(const std::vector<std::string>& items) {
  constexpr size_t kShown = 3;
  std::string out;
  for (size_t i = 0; i < std::min(items.size(), kShown); ++i) {
    if (i) out += ", ";
    out += items[i];
  }
  if (items.size() > kShown) out += ", ...";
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
      fail(file, tensor + ": shape " + shape_string(entry.shape) + " overflows the element count");
    }
  }
  entry.offset = read_u64(base + pos);
  entry.byte_size = read_u64(base + pos + 8);
  pos += 16;
  const uint64_t element_bytes = entry.dtype == kDTypeF32 ? 4 : 2;
  uint64_t expected_bytes = 0;
  if (!checked_mul(entry.element_count, element_bytes, expected_bytes) || entry.byte_size != expected_bytes) {
    fail(file, tensor + ": byte size " + std::to_string(entry.byte_size) + " does not match shape " +
                   shape_string(entry.shape) + " of " + (entry.dtype == kDTypeF32 ? "f32" : "f16"));
  }
  if (entry.offset % kAlignment != 0) {
    fail(file, tensor + ": data offset " + std::to_string(entry.offset) + " is not a multiple of 64");
  }
  if (entry.byte_size > data_size || entry.offset > data_size - entry.byte_size) {
    fail(file, tensor + ": " + std::to_string(entry.byte_size) + " bytes at data offset " +
                   std::to_string(entry.offset) + " lie outside the " + std::to_string(data_size) +
                   "-byte data region");
  }
  return entry;
}

using Schema = std::vector<std::pair<std::string, std::vector<int64_t>>>;

}  // namespace

const WeightTensor& WeightsFile::tensor(const std::string& name) const {
  const auto it = index_.find(name);
  if (it == index_.end()) {
    throw Error(ErrorCode::InvalidInput, "weights have no tensor named '" + name + "'");
  }
  return tensors_[it->second];
}

WeightsFile WeightsFile::load(const std::string& path) {
  return parse(io::read_file_bounded(path, kMaxFileBytes, "a weights file"), path);
}

WeightsFile WeightsFile::parse(const std::vector<uint8_t>& bytes, const std::string& file) {
  const uint8_t* base = bytes.data();
  const uint64_t file_size = bytes.size();

  // 1. Fixed header present, right magic and version.
  if (file_size < kHeaderSize) {
    fail(file, "truncated: " + std::to_string(file_size) + " bytes is shorter than the " + std::to_string(kHeaderSize) +
                   "-byte header");
  }
  if (!std::equal(kMagic.begin(), kMagic.end(), base)) {
    fail(file, "not a vkdps weights file (wrong magic) nor a PyTorch checkpoint");
  }
  const uint32_t version = read_u32(base + 8);
  if (version != kVersion) {
    fail(file, "unsupported format version " + std::to_string(version) + " (this build reads " +
                   std::to_string(kVersion) + ")");
  }
  const uint32_t flags = read_u32(base + 12);
  const uint32_t labels = read_u32(base + 32);
  const float min_depth = std::bit_cast<float>(read_u32(base + 36));
  const uint32_t feature_channels = read_u32(base + 40);
  const uint32_t tensor_count = read_u32(base + 44);
  const uint64_t table_size = read_u64(base + 48);
  const uint64_t data_offset = read_u64(base + 56);
  const uint64_t data_size = read_u64(base + 64);
  const uint32_t data_crc = read_u32(base + 72);
  const uint32_t header_crc = read_u32(base + kHeaderCrcOffset);

  // 2. The region the header checksum covers exists.
  if (table_size > kMaxTableSize) {
    fail(file, "tensor table size " + std::to_string(table_size) + " exceeds the 16 MiB limit");
  }
  if (data_offset % kAlignment != 0 || data_offset < kHeaderSize + table_size) {
    fail(file, "data offset " + std::to_string(data_offset) +
                   " is not a multiple of 64 at or after the end of the tensor table (byte " +
                   std::to_string(kHeaderSize + table_size) + ")");
  }
  if (file_size < data_offset) {
    fail(file, "truncated: " + std::to_string(file_size) + " bytes, but the tensor table runs to byte " +
                   std::to_string(data_offset));
  }

  // 3. Header and table are intact.
  Crc32 header_check;
  header_check.update(base, kHeaderCrcOffset);
  header_check.update(base + kHeaderSize, data_offset - kHeaderSize);
  if (header_check.value() != header_crc) {
    fail(file, "header checksum mismatch (stored " + hex32(header_crc) + ", computed " + hex32(header_check.value()) +
                   "): the header or tensor table is corrupt");
  }

  // 4. The data region is exactly the rest of the file.
  const uint64_t available = file_size - data_offset;
  if (data_size > available) {
    fail(file, "truncated: the data region needs " + std::to_string(data_size) + " bytes at offset " +
                   std::to_string(data_offset) + " but the file has only " + std::to_string(available) + " after it");
  }
  if (data_size < available) {
    fail(file, std::to_string(available - data_size) + " unexpected bytes after the data region");
  }

  // 5. Header fields.
  if (flags & ~kFlagBnFolded) fail(file, "unknown header flags " + hex32(flags & ~kFlagBnFolded));
  if (!(flags & kFlagBnFolded)) {
    fail(file,
         "BatchNorm is not folded into the weights; convert the checkpoint with "
         "vkdps convert");
  }
  WeightsFile result;
  const auto* architecture = reinterpret_cast<const char*>(base + kArchitectureOffset);
  const size_t architecture_length = std::find(architecture, architecture + kArchitectureBytes, '\0') - architecture;
  const bool padded =
      architecture_length < kArchitectureBytes &&
      std::all_of(architecture + architecture_length, architecture + kArchitectureBytes, [](char c) { return c == 0; });
  const bool printable_ascii =
      std::all_of(architecture, architecture + architecture_length, [](char c) { return c >= 0x20 && c < 0x7F; });
  if (architecture_length == 0 || !padded || !printable_ascii) {
    fail(file, "architecture field is not a NUL-padded ASCII name");
  }
  result.header_.architecture.assign(architecture, architecture_length);
  constexpr uint32_t kMaxInt = std::numeric_limits<int>::max();
  if (labels == 0 || labels > kMaxInt) {
    fail(file, "default label count " + std::to_string(labels) + " is out of range");
  }
  if (!std::isfinite(min_depth) || min_depth <= 0) {
    fail(file, "default minimum depth " + std::to_string(min_depth) + " is not a positive number");
  }
  if (feature_channels == 0 || feature_channels > kMaxInt) {
    fail(file, "feature channel count " + std::to_string(feature_channels) + " is out of range");
  }
  result.header_.default_labels = static_cast<int>(labels);
  result.header_.default_min_depth = min_depth;
  result.header_.feature_channels = static_cast<int>(feature_channels);
  if (tensor_count > kMaxTensors) {
    fail(file, "tensor count " + std::to_string(tensor_count) + " exceeds the limit of " + std::to_string(kMaxTensors));
  }

  // 6. Tensor table.
  std::vector<TableEntry> entries;
  entries.reserve(tensor_count);
  size_t pos = kHeaderSize;
  const size_t table_end = kHeaderSize + static_cast<size_t>(table_size);
  for (uint32_t i = 0; i < tensor_count; ++i) {
    entries.push_back(parse_entry(base, pos, table_end, i, data_size, file));
    const bool inserted = result.index_.emplace(entries.back().name, i).second;
    if (!inserted) fail(file, "duplicate tensor name '" + entries.back().name + "'");
  }
  if (pos != table_end) {
    fail(file, "tensor table has " + std::to_string(table_end - pos) + " unused bytes after its last entry");
  }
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

  // 7. Data intact, then decode.
  const uint8_t* data = base + data_offset;
  Crc32 data_check;
  data_check.update(data, static_cast<size_t>(data_size));
  if (data_check.value() != data_crc) {
    fail(file, "data checksum mismatch (stored " + hex32(data_crc) + ", computed " + hex32(data_check.value()) +
                   "): the tensor data is corrupt");
  }
  result.tensors_.reserve(entries.size());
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
    result.tensors_.push_back(std::move(tensor));
  }
  return result;
}

std::vector<uint8_t> WeightsFile::serialize(const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                                            bool fp16) {
  const std::string& architecture = header.architecture;
  if (architecture.empty() || architecture.size() >= kArchitectureBytes ||
      !std::all_of(architecture.begin(), architecture.end(), [](char c) { return c >= 0x20 && c < 0x7F; })) {
    fail_argument("architecture must be 1 to 15 printable ASCII characters");
  }
  if (header.default_labels < 1 || header.feature_channels < 1 || !std::isfinite(header.default_min_depth) ||
      header.default_min_depth <= 0) {
    fail_argument("header hyper-parameters must be positive");
  }
  if (tensors.size() > kMaxTensors) fail_argument("more than 65536 tensors");

  const uint64_t element_bytes = fp16 ? 2 : 4;
  std::vector<uint8_t> table;
  std::vector<uint64_t> offsets;
  std::unordered_set<std::string> names;
  uint64_t data_end = 0;
  for (const WeightTensor& tensor : tensors) {
    const std::string what = "tensor '" + printable(tensor.name) + "'";
    if (tensor.name.empty() || tensor.name.size() > kMaxNameBytes || !is_valid_name(tensor.name)) {
      fail_argument(what + ": name must be 1 to 256 bytes of UTF-8 without control characters");
    }
    if (!names.insert(tensor.name).second) fail_argument(what + " appears twice");
    if (tensor.shape.empty() || tensor.shape.size() > kMaxRank) fail_argument(what + ": rank not in 1..8");
    uint64_t count = 1;
    for (const int64_t dim : tensor.shape) {
      if (dim < 1 || static_cast<uint64_t>(dim) > kMaxDim) fail_argument(what + ": dimension out of range");
      if (!checked_mul(count, static_cast<uint64_t>(dim), count)) fail_argument(what + ": shape too large");
    }
    if (count != tensor.values.size()) {
      fail_argument(what + ": shape " + shape_string(tensor.shape) + " needs " + std::to_string(count) +
                    " values, got " + std::to_string(tensor.values.size()));
    }
    append_u16(table, static_cast<uint16_t>(tensor.name.size()));
    table.insert(table.end(), tensor.name.begin(), tensor.name.end());
    append_u8(table, fp16 ? kDTypeF16 : kDTypeF32);
    append_u8(table, static_cast<uint8_t>(tensor.shape.size()));
    for (const int64_t dim : tensor.shape) append_u64(table, static_cast<uint64_t>(dim));
    const uint64_t offset = align_up(data_end);
    append_u64(table, offset);
    append_u64(table, count * element_bytes);
    offsets.push_back(offset);
    data_end = offset + count * element_bytes;
  }
  if (table.size() > kMaxTableSize) fail_argument("tensor table exceeds 16 MiB");

  const uint64_t data_offset = align_up(kHeaderSize + table.size());
  const uint64_t data_size = align_up(data_end);
  std::vector<uint8_t> out(static_cast<size_t>(data_offset + data_size), 0);
  std::copy(kMagic.begin(), kMagic.end(), out.begin());
  store_u32(&out[8], kVersion);
  store_u32(&out[12], kFlagBnFolded);
  std::copy(architecture.begin(), architecture.end(), out.begin() + kArchitectureOffset);
  store_u32(&out[32], static_cast<uint32_t>(header.default_labels));
  store_u32(&out[36], std::bit_cast<uint32_t>(header.default_min_depth));
  store_u32(&out[40], static_cast<uint32_t>(header.feature_channels));
  store_u32(&out[44], static_cast<uint32_t>(tensors.size()));
  store_u64(&out[48], table.size());
  store_u64(&out[56], data_offset);
  store_u64(&out[64], data_size);
  std::copy(table.begin(), table.end(), out.begin() + kHeaderSize);

  uint8_t* data = out.data() + data_offset;
  for (size_t t = 0; t < tensors.size(); ++t) {
    uint8_t* target = data + offsets[t];
    for (const float value : tensors[t].values) {
      if (fp16) {
        const uint16_t half = float_to_half(value);
        target[0] = static_cast<uint8_t>(half);
        target[1] = static_cast<uint8_t>(half >> 8);
        target += 2;
      } else {
        store_u32(target, std::bit_cast<uint32_t>(value));
        target += 4;
      }
    }
  }
  Crc32 data_check;
  data_check.update(data, static_cast<size_t>(data_size));
  store_u32(&out[72], data_check.value());
  Crc32 header_check;
  header_check.update(out.data(), kHeaderCrcOffset);
  header_check.update(out.data() + kHeaderSize, static_cast<size_t>(data_offset - kHeaderSize));
  store_u32(&out[kHeaderCrcOffset], header_check.value());
  return out;
}

void WeightsFile::save(const std::string& path, const WeightsHeader& header, const std::vector<WeightTensor>& tensors,
                       bool fp16) {
  io::write_file_atomically(path, serialize(header, tensors, fp16));
}

std::vector<std::pair<std::string, std::vector<int64_t>>> dpsnet_weight_schema() {
  Schema schema;
  // Convolution followed by BatchNorm: the folded weight and the bias BN leaves.
  auto conv_bn = [&schema](const std::string& key, const std::vector<int64_t>& shape) {
    schema.emplace_back(key + ".weight", shape);
    schema.emplace_back(key + ".bias", std::vector<int64_t>{shape[0]});
  };
  auto conv = [&schema](const std::string& key, const std::vector<int64_t>& shape) {
    schema.emplace_back(key + ".weight", shape);
  };

  const std::string fe = "feature_extraction.";
  conv_bn(fe + "firstconv.0.0", {32, 3, 3, 3});
  conv_bn(fe + "firstconv.2.0", {32, 32, 3, 3});
  conv_bn(fe + "firstconv.4.0", {32, 32, 3, 3});
  // PSMNet BasicBlocks. Block 0 of layer2 and layer3 changes the channel count
  // and so carries a 1x1 downsample on its shortcut.
  struct Layer {
    int index;
    int blocks;
    int64_t in_channels;
    int64_t out_channels;
    bool downsample;
  };
  constexpr Layer kLayers[] = {
      {1, 3, 32, 32, false}, {2, 16, 32, 64, true}, {3, 3, 64, 128, true}, {4, 3, 128, 128, false}};
  for (const Layer& layer : kLayers) {
    for (int b = 0; b < layer.blocks; ++b) {
      const std::string block = fe + "layer" + std::to_string(layer.index) + "." + std::to_string(b) + ".";
      const int64_t in = b == 0 ? layer.in_channels : layer.out_channels;
      const int64_t out = layer.out_channels;
      conv_bn(block + "conv1.0.0", {out, in, 3, 3});
      conv_bn(block + "conv2.0", {out, out, 3, 3});
      if (b == 0 && layer.downsample) conv_bn(block + "downsample.0", {out, in, 1, 1});
    }
  }
  for (int branch = 1; branch <= 4; ++branch) {
    conv_bn(fe + "branch" + std::to_string(branch) + ".1.0", {32, 128, 1, 1});
  }
  conv_bn(fe + "lastconv.0.0", {128, 320, 3, 3});
  conv(fe + "lastconv.2", {32, 128, 1, 1});

  // Context network; its input is 32 reference feature channels + 1 cost slice.
  constexpr int64_t kContextChannels[] = {33, 128, 128, 128, 96, 64, 32, 1};
  for (int i = 0; i < 7; ++i) {
    conv("convs." + std::to_string(i) + ".0", {kContextChannels[i + 1], kContextChannels[i], 3, 3});
  }

  conv_bn("dres0.0.0", {32, 64, 3, 3, 3});
  conv_bn("dres0.2.0", {32, 32, 3, 3, 3});
  for (int k = 1; k <= 4; ++k) {
    conv_bn("dres" + std::to_string(k) + ".0.0", {32, 32, 3, 3, 3});
    conv_bn("dres" + std::to_string(k) + ".2.0", {32, 32, 3, 3, 3});
  }
  conv_bn("classify.0.0", {32, 32, 3, 3, 3});
  conv("classify.2", {1, 32, 3, 3, 3});
  return schema;
}

void validate_dpsnet_weights(const WeightsFile& file, const std::string& name_for_errors) {
  const WeightsHeader& header = file.header();
  if (header.architecture != "dpsnet") {
    fail(name_for_errors, "architecture is '" + header.architecture + "', expected 'dpsnet'");
  }
  if (header.feature_channels != 32) {
    fail(name_for_errors, "feature channel count is " + std::to_string(header.feature_channels) + ", DPSNet's is 32");
  }
  const Schema schema = dpsnet_weight_schema();
  std::vector<std::string> missing;
  std::vector<std::string> misshapen;
  std::unordered_set<std::string> expected;
  for (const auto& [name, shape] : schema) {
    expected.insert(name);
    if (!file.has(name)) {
      missing.push_back(name);
    } else if (file.tensor(name).shape != shape) {
      misshapen.push_back(name + " is " + shape_string(file.tensor(name).shape) + ", expected " + shape_string(shape));
    }
  }
  std::vector<std::string> unexpected;
  for (const WeightTensor& tensor : file.tensors()) {
    if (!expected.count(tensor.name)) unexpected.push_back(tensor.name);
  }
  std::vector<std::string> problems;
  if (!missing.empty()) {
    problems.push_back("missing " + count_of(missing.size(), "tensor") + " (first: " + first_few(missing) + ")");
  }
  if (!unexpected.empty()) {
    problems.push_back(count_of(unexpected.size(), "unexpected tensor") + " (first: " + first_few(unexpected) + ")");
  }
  if (!misshapen.empty()) {
    problems.push_back(count_of(misshapen.size(), "misshapen tensor") + " (first: " + first_few(misshapen) + ")");
  }
  if (!problems.empty()) {
    std::string message = "not DPSNet weights: ";
    for (size_t i = 0; i < problems.size(); ++i) message += (i ? "; " : "") + problems[i];
    fail(name_for_errors, message);
  }
  for (const auto& [name, shape] : schema) {
    const std::vector<float>& values = file.tensor(name).values;
    const auto bad = std::find_if(values.begin(), values.end(), [](float v) { return !std::isfinite(v); });
    if (bad != values.end()) {
      fail(name_for_errors, "tensor '" + name + "' has a non-finite value (" + std::to_string(*bad) + ") at index " +
                                std::to_string(bad - values.begin()));
    }
  }
}

}  // namespace vkdps
