// Pieces of error messages: text from a possibly hostile file made safe to
// show, shapes, counts and short lists.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace vkdps {

// `text` with every byte outside printable ASCII written as \xNN (lower-case
// hex); at most `max_chars` bytes of it, then "..." when there were more.
std::string printable(std::string_view text, size_t max_chars = std::string_view::npos);

// "[32, 3, 3, 3]".
std::string shape_text(const std::vector<int64_t>& shape);

// "1 tensor", "3 tensors".
std::string count_of(size_t count, const std::string& noun);

// "a, b, c" for the first three items, then ", ..." when there are more, so
// that a message stays readable when a file is entirely wrong.
std::string first_few(const std::vector<std::string>& items);

// "missing 2 <noun>s (first: a, b); 1 unexpected <noun> (first: c); ..." for
// the lists that are not empty, "" when all are.
std::string mismatch_text(const std::vector<std::string>& missing, const std::vector<std::string>& unexpected,
                          const std::vector<std::string>& misshapen, const std::string& noun);

}  // namespace vkdps
