// The .npy format: https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html
// A 6-byte magic, a version, a little-endian header length, then a Python
// dict literal such as {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
// padded with spaces and a newline, then the raw element data.
#include "io/npy.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <string_view>

#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps {
namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicBytes = 6;
// numpy itself refuses headers above 10,000 bytes by default.
constexpr size_t kMaxHeaderBytes = 65536;
constexpr size_t kHeaderAlignment = 64;

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ": " + what);
}

// Bytes per element for the dtypes this reader supports, or 0.
size_t item_size(std::string_view dtype) {
  if (dtype == "<f4") return 4;
  if (dtype == "<f8") return 8;
  if (dtype == "|u1") return 1;
  if (dtype == "<u2") return 2;
  return 0;
}

bool checked_element_count(const std::vector<size_t>& shape, size_t& count) {
  count = 1;
  for (const size_t dim : shape) {
    if (dim != 0 && count > std::numeric_limits<size_t>::max() / dim) return false;
    count *= dim;
  }
  return true;
}

std::string shape_string(const std::vector<size_t>& shape) {
  std::string out = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) out += ", ";
    out += std::to_string(shape[i]);
  }
  // A 1-tuple needs its trailing comma in Python syntax.
  return out + (shape.size() == 1 ? ",)" : ")");
}

// Parses the dict literal numpy writes. Only the three keys numpy defines are
// accepted, in any order, as numpy's own reader does.
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& path) : text_(text), path_(path) {}

  void parse(std::string& descr, bool& fortran_order, std::vector<size_t>& shape) {
    std::optional<std::string> descr_value;
    std::optional<bool> fortran_value;
    std::optional<std::vector<size_t>> shape_value;
    expect('{');
    while (!accept('}')) {
      const std::string key = parse_string();
      expect(':');
      if (key == "descr") {
        skip_space();
        if (pos_ < text_.size() && text_[pos_] == '[') {
          fail(path_, "unsupported dtype: structured arrays are not supported");
        }
        descr_value = parse_string();
      } else if (key == "fortran_order") {
        fortran_value = parse_bool();
      } else if (key == "shape") {
        shape_value = parse_shape();
      } else {
        error("unknown key '" + key + "'");
      }
      if (!accept(',')) {
        expect('}');
        break;
      }
    }
    skip_space();
    if (pos_ != text_.size()) error("unexpected text after the dictionary");
    if (!descr_value || !fortran_value || !shape_value) {
      error("needs the keys 'descr', 'fortran_order' and 'shape'");
    }
    descr = *descr_value;
    fortran_order = *fortran_value;
    shape = *shape_value;
  }

 private:
  [[noreturn]] void error(const std::string& what) {
    fail(path_, "malformed .npy header (" + what + " at character " + std::to_string(pos_) + ")");
  }

  void skip_space() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\n')) ++pos_;
  }

  bool accept(char c) {
    skip_space();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }

  void expect(char c) {
    if (!accept(c)) error(std::string("expected '") + c + "'");
  }

  bool accept_word(std::string_view word) {
    skip_space();
    if (text_.substr(pos_, word.size()) != word) return false;
    pos_ += word.size();
    return true;
  }

  std::string parse_string() {
    skip_space();
    if (pos_ >= text_.size() || (text_[pos_] != '\'' && text_[pos_] != '"')) {
      error("expected a quoted string");
    }
    const char quote = text_[pos_++];
    const size_t end = text_.find(quote, pos_);
    if (end == std::string_view::npos) error("unterminated string");
    std::string value(text_.substr(pos_, end - pos_));
    pos_ = end + 1;
    return value;
  }

  bool parse_bool() {
    if (accept_word("True")) return true;
    if (accept_word("False")) return false;
    error("expected True or False");
  }

  std::vector<size_t> parse_shape() {
    std::vector<size_t> shape;
    expect('(');
    while (!accept(')')) {
      skip_space();
      const size_t start = pos_;
      size_t dim = 0;
      while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') {
        const size_t digit = static_cast<size_t>(text_[pos_] - '0');
        if (dim > (std::numeric_limits<size_t>::max() - digit) / 10) error("dimension too large");
        dim = dim * 10 + digit;
        ++pos_;
      }
      if (pos_ == start) error("expected a non-negative integer dimension");
      shape.push_back(dim);
      if (!accept(',')) {
        expect(')');
        break;
      }
    }
    return shape;
  }

  std::string_view text_;
  const std::string& path_;
  size_t pos_ = 0;
};

template <typename T>
std::vector<T> convert(const NpyArray& array) {
  const size_t size = item_size(array.dtype);
  if (size == 0) {
    throw Error(ErrorCode::InvalidArgument, "unsupported .npy dtype '" + array.dtype + "'");
  }
  size_t count = 0;
  if (!checked_element_count(array.shape, count) || array.bytes.size() / size != count ||
      array.bytes.size() % size != 0) {
    throw Error(ErrorCode::InvalidArgument, "npy array of shape " + shape_string(array.shape) + " has " +
                                                std::to_string(array.bytes.size()) + " bytes of " + array.dtype);
  }
  std::vector<T> values(count);
  const uint8_t* p = array.bytes.data();
  // Assemble little-endian words byte by byte so big-endian hosts work too.
  auto word = [&p](size_t bytes) {
    uint64_t v = 0;
    for (size_t i = 0; i < bytes; ++i) v |= uint64_t{p[i]} << (8 * i);
    p += bytes;
    return v;
  };
  for (T& value : values) {
    if (array.dtype == "<f4") {
      value = static_cast<T>(std::bit_cast<float>(static_cast<uint32_t>(word(4))));
    } else if (array.dtype == "<f8") {
      value = static_cast<T>(std::bit_cast<double>(word(8)));
    } else {
      value = static_cast<T>(word(size));  // |u1 or <u2
    }
  }
  return values;
}

void read_exactly(std::ifstream& in, const std::string& path, uint8_t* target, size_t count, const char* what) {
  in.read(reinterpret_cast<char*>(target), static_cast<std::streamsize>(count));
  if (static_cast<size_t>(in.gcount()) != count) fail(path, std::string("truncated ") + what);
}

struct HeaderPlace {
  size_t start;   // the header's first byte
  size_t length;  // in bytes
};

// The magic, the format version and the header length it is stored in.
HeaderPlace read_preamble(std::ifstream& in, const std::string& path, uint64_t file_size) {
  std::array<uint8_t, 12> preamble{};
  if (file_size < 10) fail(path, "truncated: " + std::to_string(file_size) + " bytes is no .npy file");
  read_exactly(in, path, preamble.data(), 8, "preamble");
  if (!std::equal(kMagic, kMagic + kMagicBytes, reinterpret_cast<const char*>(preamble.data()))) {
    fail(path, "not a .npy file (wrong magic)");
  }
  const uint8_t major = preamble[6];
  const uint8_t minor = preamble[7];
  HeaderPlace place{0, 0};
  if (major == 1 && minor == 0) {
    read_exactly(in, path, preamble.data() + 8, 2, "header length");
    place.length = preamble[8] | (size_t{preamble[9]} << 8);
    place.start = 10;
  } else if (major == 2 && minor == 0) {
    read_exactly(in, path, preamble.data() + 8, 4, "header length");
    place.length =
        preamble[8] | (size_t{preamble[9]} << 8) | (size_t{preamble[10]} << 16) | (size_t{preamble[11]} << 24);
    place.start = 12;
  } else {
    fail(path, "unsupported .npy format version " + std::to_string(major) + "." + std::to_string(minor) +
                   " (supported: 1.0, 2.0)");
  }
  if (place.length > kMaxHeaderBytes) {
    fail(path, ".npy header of " + std::to_string(place.length) + " bytes is implausibly long");
  }
  if (file_size < place.start + place.length) fail(path, "truncated .npy header");
  return place;
}

// The bytes of `array`'s data, after checking its order, dtype and shape, and
// that exactly that many are `available` after the header.
size_t checked_data_bytes(const NpyArray& array, bool fortran_order, uintmax_t available, const std::string& path) {
  if (fortran_order) {
    fail(path, "Fortran-order arrays are not supported; save np.ascontiguousarray(a) instead");
  }
  const size_t size = item_size(array.dtype);
  if (size == 0) {
    fail(path, "unsupported dtype '" + array.dtype + "' (supported: <f4, <f8, |u1, <u2)");
  }
  size_t count = 0;
  if (!checked_element_count(array.shape, count) || count > std::numeric_limits<size_t>::max() / size) {
    fail(path, "shape " + shape_string(array.shape) + " is too large");
  }
  const size_t data_bytes = count * size;
  if (available < data_bytes) {
    fail(path, "truncated: shape " + shape_string(array.shape) + " of " + array.dtype + " needs " +
                   std::to_string(data_bytes) + " data bytes, the file has " + std::to_string(available));
  }
  if (available > data_bytes) {
    fail(path, std::to_string(available - data_bytes) + " unexpected bytes after the data of shape " +
                   shape_string(array.shape));
  }
  return data_bytes;
}

}  // namespace

NpyArray read_npy(const std::string& path) {
  const uint64_t file_size = regular_file_size(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, std::string("cannot open: ") + std::strerror(errno));
  const HeaderPlace place = read_preamble(in, path, file_size);
  std::string header(place.length, '\0');
  read_exactly(in, path, reinterpret_cast<uint8_t*>(header.data()), place.length, "header");

  NpyArray array;
  bool fortran_order = false;
  HeaderParser(header, path).parse(array.dtype, fortran_order, array.shape);
  const uintmax_t available = file_size - place.start - place.length;
  const size_t data_bytes = checked_data_bytes(array, fortran_order, available, path);
  if (data_bytes > kMaxNpyDataBytes)
    fail(path, "shape " + shape_string(array.shape) + " holds " + std::to_string(data_bytes) +
                   " data bytes, more than the " + std::to_string(kMaxNpyDataBytes >> 20) + " MiB vkdps reads");
  array.bytes.resize(data_bytes);
  read_exactly(in, path, array.bytes.data(), data_bytes, "data");
  return array;
}

std::vector<float> npy_as_float(const NpyArray& array) { return convert<float>(array); }

std::vector<double> npy_as_double(const NpyArray& array) { return convert<double>(array); }

void write_npy_f32(const std::string& path, const std::vector<size_t>& shape, const float* data) {
  size_t count = 0;
  if (!checked_element_count(shape, count) || count > std::numeric_limits<size_t>::max() / 4) {
    throw Error(ErrorCode::InvalidArgument, path + ": shape " + shape_string(shape) + " is too large");
  }
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': " + shape_string(shape) + ", }";
  // numpy pads with spaces and a final newline so the data starts 64-byte aligned.
  const size_t unpadded = 10 + header.size() + 1;
  header.append((kHeaderAlignment - unpadded % kHeaderAlignment) % kHeaderAlignment, ' ');
  header += '\n';
  if (header.size() > std::numeric_limits<uint16_t>::max()) {
    throw Error(ErrorCode::InvalidArgument,
                path + ": shape " + shape_string(shape) + " needs a header too long for .npy version 1.0");
  }
  std::vector<uint8_t> bytes(kMagic, kMagic + kMagicBytes);
  bytes.push_back(1);  // version 1.0
  bytes.push_back(0);
  bytes.push_back(static_cast<uint8_t>(header.size()));
  bytes.push_back(static_cast<uint8_t>(header.size() >> 8));
  bytes.insert(bytes.end(), header.begin(), header.end());
  bytes.reserve(bytes.size() + count * 4);
  for (size_t i = 0; i < count; ++i) {
    const uint32_t bits = std::bit_cast<uint32_t>(data[i]);
    for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<uint8_t>(bits >> (8 * b)));
  }

  write_file_atomically(path, bytes);
}

}  // namespace vkdps
