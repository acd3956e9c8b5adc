#include "util/atomic_file.hpp"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sys/stat.h>

#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps {
namespace {

// stat (following links) or lstat of an output path; false when nothing is there.
bool inspect(const std::string& path, bool follow_links, struct stat* st) {
  if ((follow_links ? ::stat(path.c_str(), st) : ::lstat(path.c_str(), st)) == 0) return true;
  if (errno == ENOENT) return false;
  throw Error(ErrorCode::Io, path + ": cannot inspect the output path: " + std::strerror(errno));
}

}  // namespace

void check_output_file(const std::string& path) {
  struct stat st {};
  if (inspect(path, false, &st) && !S_ISREG(st.st_mode))
    throw Error(ErrorCode::InvalidArgument, path + ": exists and is " + file_kind(st.st_mode) +
                                                ", not a regular file; vkdps writes a new file and renames it "
                                                "over the old, which would replace it");
}

void check_output_directory(const std::string& path) {
  struct stat st {};
  if (inspect(path, true, &st) && !S_ISDIR(st.st_mode))
    throw Error(ErrorCode::InvalidArgument, path + ": exists and is " + file_kind(st.st_mode) +
                                                ", not a folder; give a new or existing folder as the output");
}

void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes) {
  check_output_file(path);
  // A random suffix keeps concurrent writers of the same path apart.
  const std::string temp = path + ".tmp-" + std::to_string(std::random_device{}());
  std::error_code ignored;
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) {
      throw Error(ErrorCode::Io, path + ": cannot create " + temp + ": " + std::strerror(errno));
    }
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) {
      std::filesystem::remove(temp, ignored);
      throw Error(ErrorCode::Io, path + ": writing " + temp + " failed");
    }
  }
  std::error_code error;
  std::filesystem::rename(temp, path, error);
  if (error) {
    std::filesystem::remove(temp, ignored);
    throw Error(ErrorCode::Io, path + ": cannot rename " + temp + " to it: " + error.message());
  }
}

}  // namespace vkdps
