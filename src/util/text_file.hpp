// Line-by-line reading of text inputs within stated bounds: the file must be
// a regular file (checked before it is opened, so a FIFO cannot block the
// reader), no larger than its cap, and no line longer than its cap, so a
// binary file without newlines is never read into one huge string.
#pragma once

#include <cstddef>
#include <cstdint>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

namespace vkdps {

struct TextLimits {
  size_t max_line_bytes = 0;
  uint64_t max_file_bytes = 0;
};

class TextFile {
 public:
  // `what` names the kind of file in the size message ("a pair file").
  // Throws vkdps::Error(InvalidInput, "<path>: ...").
  TextFile(const std::string& path, TextLimits limits, const std::string& what);

  // The next line without its "\n" or "\r\n"; false at the end of the file. Throws
  // Error(Io) when the file ends before the size it had when opened: a read error (EIO)
  // or a file cut short while read reads as an early end, which would drop lines silently.
  bool next(std::string& line);

  // Throws InvalidInput "<path>:<line>: <what>" at the line last read.
  [[noreturn]] void error(const std::string& what) const;
  [[noreturn]] void error_at(size_t line, const std::string& what) const;

  const std::string& path() const { return path_; }
  size_t line_number() const { return line_number_; }

 private:
  void check_whole() const;  // at the end: every byte of the file's size was read
  std::string path_;
  TextLimits limits_;
  std::ifstream in_;
  uint64_t size_ = 0, consumed_ = 0;  // bytes at opening, and read since
  size_t line_number_ = 0;
};

// The fields of a line separated by spaces, tabs and the like.
std::vector<std::string_view> split_fields(std::string_view line);

}  // namespace vkdps
