#include "util/paths.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <filesystem>
#include <system_error>

#include "vkdps/error.hpp"

namespace vkdps {
namespace fs = std::filesystem;
namespace {

// The folder as the file system resolves it: absolute, with every symbolic link of the
// part that exists resolved and "." and ".." removed.
fs::path resolved(const fs::path& folder) {
  std::error_code error;
  fs::path path = fs::weakly_canonical(fs::absolute(folder), error);
  return error ? fs::absolute(folder).lexically_normal() : path;
}

bool same_file(const struct stat& a, const struct stat& b) { return a.st_dev == b.st_dev && a.st_ino == b.st_ino; }

}  // namespace

bool folder_within(const std::string& inner, const std::string& outer) {
  const fs::path in = resolved(inner), out = resolved(outer);
  const auto [mismatch, unused] = std::mismatch(out.begin(), out.end(), in.begin(), in.end());
  if (mismatch == out.end()) return true;
  struct stat outer_stat {};
  if (::stat(out.c_str(), &outer_stat) != 0) return false;
  for (fs::path up = in; up.has_relative_path(); up = up.parent_path()) {
    struct stat st {};
    if (::stat(up.c_str(), &st) == 0 && same_file(st, outer_stat)) return true;
  }
  return false;
}

void check_output_apart(const std::string& output, const std::string& output_what, const std::string& input,
                        const std::string& input_what, bool or_containing) {
  const bool inside = folder_within(output, input);
  if (!inside && !(or_containing && folder_within(input, output))) return;
  throw Error(ErrorCode::InvalidArgument, output_what + " " + output + (inside ? " is or lies inside " : " holds ") +
                                              input_what + " " + input +
                                              ": writing there could replace its files; choose a folder outside it");
}

void check_not_same_file(const std::string& output, const std::string& input, const std::string& input_what) {
  struct stat out {
  }, in{};
  if (::stat(output.c_str(), &out) == 0 && ::stat(input.c_str(), &in) == 0 && same_file(out, in))
    throw Error(ErrorCode::InvalidArgument, output + ": is the " + input_what + " " + input +
                                                " itself; writing it would replace the input, give another file");
}

}  // namespace vkdps
