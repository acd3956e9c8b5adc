// Integers in arguments, parsed strictly: decimal digits with an optional sign and nothing
// else, within the range given. sscanf's %d and strtol take leading blanks, a trailing
// anything (with %c tricks), octal for a leading 0 and hexadecimal for 0x, and wrap a value
// beyond int silently (2/4294967298 read as 2/2); every such text is refused here, naming
// the option and the value.
#pragma once

#include <charconv>
#include <cstdint>
#include <string>
#include <string_view>

#include "vkdps/io/image.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps::cli {

// Whether `text` is a plain decimal integer within [lowest, highest]; its value in *value.
inline bool parse_integer(std::string_view text, int64_t lowest, int64_t highest, int64_t* value) {
  if (!text.empty() && text.front() == '+') text.remove_prefix(1);
  if (text.empty() || text.size() > 20) return false;
  for (size_t i = 0; i < text.size(); ++i)
    if (!(text[i] >= '0' && text[i] <= '9') && !(i == 0 && text[i] == '-' && text.size() > 1)) return false;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), *value);
  return error == std::errc() && end == text.data() + text.size() && *value >= lowest && *value <= highest;
}

// "WIDTHxHEIGHT" (or with X), each side 1 to kMaxImageSide. Throws InvalidArgument naming
// the option and the text.
inline void parse_size(const std::string& text, const std::string& option, int* width, int* height) {
  const size_t x = text.find_first_of("xX");
  int64_t w = 0, h = 0;
  if (x == std::string::npos || !parse_integer(std::string_view(text).substr(0, x), 1, io::kMaxImageSide, &w) ||
      !parse_integer(std::string_view(text).substr(x + 1), 1, io::kMaxImageSide, &h))
    throw Error(ErrorCode::InvalidArgument, option + " " + text +
                                                ": expected WIDTHxHEIGHT, each a whole number from 1 to " +
                                                std::to_string(io::kMaxImageSide) + ", e.g. 640x480");
  *width = static_cast<int>(w);
  *height = static_cast<int>(h);
}

// "I/N" with 1 <= I <= N <= the largest int. Throws InvalidArgument naming the option and the text.
inline void parse_shard(const std::string& text, const std::string& option, int* index, int* count) {
  const size_t slash = text.find('/');
  int64_t i = 0, n = 0;
  if (slash == std::string::npos || !parse_integer(std::string_view(text).substr(0, slash), 1, INT32_MAX, &i) ||
      !parse_integer(std::string_view(text).substr(slash + 1), 1, INT32_MAX, &n) || i > n)
    throw Error(ErrorCode::InvalidArgument,
                option + " " + text + ": expected I/N, whole numbers with 1 <= I <= N <= " + std::to_string(INT32_MAX));
  *index = static_cast<int>(i);
  *count = static_cast<int>(n);
}

}  // namespace vkdps::cli
