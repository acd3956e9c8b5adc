#include "util/text.hpp"

#include <algorithm>

namespace vkdps {

std::string printable(std::string_view text, size_t max_chars) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  for (const char c : text.substr(0, std::min(max_chars, text.size()))) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte >= 0x20 && byte < 0x7F) {
      out += c;
    } else {
      out += "\\x";
      out += kHex[byte >> 4];
      out += kHex[byte & 0xFu];
    }
  }
  return text.size() > max_chars ? out + "..." : out;
}

std::string shape_text(const std::vector<int64_t>& shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
  return out + "]";
}

std::string count_of(size_t count, const std::string& noun) {
  return std::to_string(count) + " " + noun + (count == 1 ? "" : "s");
}

std::string first_few(const std::vector<std::string>& items) {
  constexpr size_t kShown = 3;
  std::string out;
  for (size_t i = 0; i < std::min(items.size(), kShown); ++i) out += (i ? ", " : "") + items[i];
  return items.size() > kShown ? out + ", ..." : out;
}

std::string mismatch_text(const std::vector<std::string>& missing, const std::vector<std::string>& unexpected,
                          const std::vector<std::string>& misshapen, const std::string& noun) {
  std::string out;
  auto add = [&](const std::vector<std::string>& items, const std::string& counted) {
    if (items.empty()) return;
    out += (out.empty() ? "" : "; ") + counted + " (first: " + first_few(items) + ")";
  };
  add(missing, "missing " + count_of(missing.size(), noun));
  add(unexpected, count_of(unexpected.size(), "unexpected " + noun));
  add(misshapen, count_of(misshapen.size(), "misshapen " + noun));
  return out;
}

}  // namespace vkdps
