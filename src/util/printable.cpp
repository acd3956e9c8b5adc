#include "util/printable.hpp"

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

}  // namespace vkdps
