// Whether an output would replace an input: the command line's and the Python
// module's checks before any work. Paths are compared by the device and inode
// of each folder on the way up, not by their text, so a symbolic link, a hard
// link, a bind mount or a path with `..` in it is seen for what it names.
#pragma once

#include <sys/stat.h>

#include <filesystem>
#include <optional>
#include <string>
#include <system_error>

#include "vkdps/vkdps.hpp"

namespace vkdps::cli {

struct FileId {
  dev_t device = 0;
  ino_t inode = 0;
  bool operator==(const FileId&) const = default;
};

// The identity of what `path` names (links followed), or none when nothing is there.
inline std::optional<FileId> file_id(const std::filesystem::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return std::nullopt;
  return FileId{st.st_dev, st.st_ino};
}

// Whether `inner` is the folder `outer` or lies somewhere below it. `inner` need not exist
// yet: its nearest existing ancestor, with every link in it resolved, is where it will be.
inline bool is_within(const std::filesystem::path& inner, const std::filesystem::path& outer) {
  const std::optional<FileId> target = file_id(outer);
  if (!target) return false;
  std::error_code error;
  std::filesystem::path p = std::filesystem::weakly_canonical(std::filesystem::absolute(inner, error), error);
  if (error) return false;
  for (;;) {
    if (file_id(p) == target) return true;
    if (!p.has_relative_path()) return false;
    p = p.parent_path();
  }
}

// Refuses an output folder that is the input folder, lies inside it or contains it: what the
// output writes (depth/, colmap/, its files) could replace what the input holds. `option`
// and `input_role` name the two in the message.
inline void check_output_apart(const std::string& output, const std::string& option, const std::string& input,
                               const std::string& input_role) {
  const std::string pair = option + " " + output + " and " + input_role + " " + input;
  if (is_within(output, input))
    throw Error(ErrorCode::InvalidArgument,
                pair + ": the output is " + (file_id(output) == file_id(input) ? "the same folder as" : "inside") +
                    " the " + input_role + "; writing there could replace its files, give a folder outside it");
  if (is_within(input, output))
    throw Error(ErrorCode::InvalidArgument, pair + ": the output contains the " + input_role +
                                                "; writing there could replace its files, give " +
                                                "a folder outside it");
}

// Refuses an output file that is the input file itself (the same inode, through any link).
inline void check_not_same_file(const std::string& output, const std::string& input, const std::string& input_role) {
  const std::optional<FileId> out = file_id(output);
  if (out && out == file_id(input))
    throw Error(ErrorCode::InvalidArgument, output + ": is the " + input_role + " " + input +
                                                " itself; writing it would replace the input, give another file");
}

}  // namespace vkdps::cli
