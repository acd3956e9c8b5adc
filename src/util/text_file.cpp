#include "util/text_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps {

TextFile::TextFile(const std::string& path, TextLimits limits, const std::string& what) : path_(path), limits_(limits) {
  const uint64_t size = regular_file_size(path);
  if (size > limits.max_file_bytes) {
    throw Error(ErrorCode::InvalidInput, path + ": " + std::to_string(size) + " bytes is more than the " +
                                             std::to_string(limits.max_file_bytes >> 20) + " MiB " + what +
                                             " may have");
  }
  in_.open(path, std::ios::binary);
  if (!in_) throw Error(ErrorCode::InvalidInput, path + ": cannot open: " + std::strerror(errno));
  size_ = size;
}

bool TextFile::next(std::string& line) {
  using Traits = std::char_traits<char>;
  line.clear();
  std::streambuf& buffer = *in_.rdbuf();
  Traits::int_type c = buffer.sbumpc();
  if (Traits::eq_int_type(c, Traits::eof())) {
    check_whole();
    return false;
  }
  ++line_number_;
  for (; !Traits::eq_int_type(c, Traits::eof()) && c != '\n'; c = buffer.sbumpc()) {
    ++consumed_;
    if (line.size() == limits_.max_line_bytes) {
      error("line longer than " + std::to_string(limits_.max_line_bytes) + " bytes (not a text file?)");
    }
    line.push_back(Traits::to_char_type(c));
  }
  if (Traits::eq_int_type(c, Traits::eof())) {
    check_whole();
  } else {
    ++consumed_;  // the newline
  }
  if (!line.empty() && line.back() == '\r') line.pop_back();
  return true;
}

void TextFile::check_whole() const {
  if (consumed_ < size_)
    throw Error(ErrorCode::Io, path_ + ": reading failed after " + std::to_string(consumed_) + " of its " +
                                   std::to_string(size_) + " bytes (a read error, or the file shrank while read)");
}

void TextFile::error(const std::string& what) const { error_at(line_number_, what); }

void TextFile::error_at(size_t line, const std::string& what) const {
  throw Error(ErrorCode::InvalidInput, path_ + ":" + std::to_string(line) + ": " + what);
}

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> fields;
  constexpr std::string_view kSpace = " \t\v\f\r";
  for (size_t pos = line.find_first_not_of(kSpace); pos != std::string_view::npos;) {
    const size_t end = std::min(line.find_first_of(kSpace, pos), line.size());
    fields.push_back(line.substr(pos, end - pos));
    pos = line.find_first_not_of(kSpace, end);
  }
  return fields;
}

}  // namespace vkdps
