// Text from a possibly hostile file (a name, a token), made safe to put into a
// one-line message.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace vkdps {

// `text` with every byte outside printable ASCII written as \xNN (lower-case
// hex); at most `max_chars` bytes of it, then "..." when there were more.
std::string printable(std::string_view text, size_t max_chars = std::string_view::npos);

}  // namespace vkdps
