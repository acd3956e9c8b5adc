#include "util/atomic_file.hpp"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "vkdps/error.hpp"

namespace vkdps {

void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes) {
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
