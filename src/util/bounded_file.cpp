#include "util/bounded_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "vkdps/error.hpp"

namespace vkdps {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ": " + what);
}

std::string size_text(uint64_t bytes) {
  if (bytes % (uint64_t{1} << 30) == 0) return std::to_string(bytes >> 30) + " GiB";
  if (bytes % (uint64_t{1} << 20) == 0) return std::to_string(bytes >> 20) + " MiB";
  return std::to_string(bytes) + " bytes";
}

}  // namespace

uint64_t regular_file_size(const std::string& path) {
  std::error_code error;
  const auto status = std::filesystem::status(path, error);
  if (status.type() == std::filesystem::file_type::not_found) fail(path, "cannot open: no such file");
  if (error) fail(path, "cannot open: " + error.message());
  if (!std::filesystem::is_regular_file(status)) fail(path, "not a regular file");
  const uint64_t size = std::filesystem::file_size(path, error);
  if (error) fail(path, "cannot determine the size: " + error.message());
  return size;
}

std::vector<uint8_t> read_file_bounded(const std::string& path, uint64_t max_bytes, const std::string& what) {
  const uint64_t size = regular_file_size(path);
  if (size > max_bytes) {
    fail(path, std::to_string(size) + " bytes is more than the " + size_text(max_bytes) + " " + what + " may have");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, std::string("cannot open: ") + std::strerror(errno));
  std::vector<uint8_t> bytes(static_cast<size_t>(size));
  constexpr size_t kChunk = size_t{1} << 20;
  for (size_t done = 0; done < bytes.size();) {
    const size_t chunk = std::min(kChunk, bytes.size() - done);
    in.read(reinterpret_cast<char*>(bytes.data() + done), static_cast<std::streamsize>(chunk));
    if (static_cast<size_t>(in.gcount()) != chunk) {
      fail(path, "read failed after " + std::to_string(done + in.gcount()) + " of " + std::to_string(size) + " bytes");
    }
    done += chunk;
  }
  return bytes;
}

}  // namespace vkdps
