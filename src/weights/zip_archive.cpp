#include "weights/zip_archive.hpp"

#include <zip.h>

#include <utility>

#include "vkdps/error.hpp"

namespace vkdps {
namespace {

// Deflate expands at most about 1032:1; anything claiming more is a lie (or a
// zip bomb), refused before its buffer is allocated.
constexpr uint64_t kMaxDeflateRatio = 1032;

[[noreturn]] void fail(const std::string& name, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, name + ": " + what);
}

std::string error_text(zip_error_t* error) { return zip_error_strerror(error); }

}  // namespace

ZipArchive::ZipArchive(std::span<const uint8_t> bytes, std::string name_for_errors)
    : name_(std::move(name_for_errors)) {
  zip_error_t error;
  zip_error_init(&error);
  zip_source_t* source = zip_source_buffer_create(bytes.data(), bytes.size(), 0, &error);
  if (!source) {
    const std::string text = error_text(&error);
    zip_error_fini(&error);
    fail(name_, "cannot read as a zip archive: " + text);
  }
  archive_ = zip_open_from_source(source, ZIP_RDONLY | ZIP_CHECKCONS, &error);
  if (!archive_) {
    zip_source_free(source);
    const std::string text = error_text(&error);
    zip_error_fini(&error);
    fail(name_, "not a readable zip archive: " + text);
  }
  zip_error_fini(&error);
}

ZipArchive::~ZipArchive() {
  if (archive_) zip_discard(archive_);
}

ZipArchive::ZipArchive(ZipArchive&& other) noexcept
    : name_(std::move(other.name_)), archive_(std::exchange(other.archive_, nullptr)) {}

ZipArchive& ZipArchive::operator=(ZipArchive&& other) noexcept {
  if (this != &other) {
    if (archive_) zip_discard(archive_);
    name_ = std::move(other.name_);
    archive_ = std::exchange(other.archive_, nullptr);
  }
  return *this;
}

std::vector<std::string> ZipArchive::names() const {
  std::vector<std::string> out;
  const zip_int64_t count = zip_get_num_entries(archive_, 0);
  for (zip_int64_t i = 0; i < count; ++i) {
    const char* entry = zip_get_name(archive_, static_cast<zip_uint64_t>(i), ZIP_FL_ENC_RAW);
    if (entry) out.emplace_back(entry);
  }
  return out;
}

std::optional<uint64_t> ZipArchive::size(const std::string& name) const {
  zip_stat_t stat;
  zip_stat_init(&stat);
  if (zip_stat(archive_, name.c_str(), ZIP_FL_ENC_RAW, &stat) != 0 || !(stat.valid & ZIP_STAT_SIZE)) {
    return std::nullopt;
  }
  return stat.size;
}

std::optional<std::vector<uint8_t>> ZipArchive::read(const std::string& name, uint64_t max_bytes) const {
  const zip_int64_t index = zip_name_locate(archive_, name.c_str(), ZIP_FL_ENC_RAW);
  if (index < 0) return std::nullopt;
  zip_stat_t stat;
  zip_stat_init(&stat);
  if (zip_stat_index(archive_, static_cast<zip_uint64_t>(index), 0, &stat) != 0 || !(stat.valid & ZIP_STAT_SIZE) ||
      !(stat.valid & ZIP_STAT_COMP_SIZE)) {
    fail(name_, name + ": cannot read the zip entry's sizes: " + zip_strerror(archive_));
  }
  const uint64_t size = stat.size;
  if (size > max_bytes) {
    fail(name_, name + ": zip entry of " + std::to_string(size) + " bytes, more than the " + std::to_string(max_bytes) +
                    " expected");
  }
  if (size / kMaxDeflateRatio > stat.comp_size) {
    fail(name_, name + ": zip entry claims " + std::to_string(size) + " bytes from " + std::to_string(stat.comp_size) +
                    " compressed ones, more than deflate can produce");
  }
  zip_file_t* file = zip_fopen_index(archive_, static_cast<zip_uint64_t>(index), 0);
  if (!file) fail(name_, name + ": cannot open the zip entry: " + zip_strerror(archive_));
  std::vector<uint8_t> out(static_cast<size_t>(size));
  uint64_t done = 0;
  while (done < size) {
    const zip_int64_t got = zip_fread(file, out.data() + done, size - done);
    if (got <= 0) break;
    done += static_cast<uint64_t>(got);
  }
  // One more read sees the end, where libzip checks the entry's CRC-32.
  uint8_t extra = 0;
  const zip_int64_t tail = done == size ? zip_fread(file, &extra, 1) : -1;
  const std::string file_error = zip_error_strerror(zip_file_get_error(file));
  zip_fclose(file);
  if (done != size || tail != 0) {
    fail(name_, name + ": cannot read the zip entry (" + std::to_string(done) + " of " + std::to_string(size) +
                    " bytes): " + file_error);
  }
  return out;
}

}  // namespace vkdps
