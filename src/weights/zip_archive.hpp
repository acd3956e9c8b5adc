// Read-only access to a zip archive held in memory, through libzip (PyTorch's
// zip checkpoint format is an ordinary zip file). Entry sizes are checked
// before anything is allocated for them.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

struct zip;

namespace vkdps {

class ZipArchive {
 public:
  // `bytes` must outlive the archive. Throws vkdps::Error(InvalidInput,
  // "<name_for_errors>: ...") when it is not a readable zip file.
  ZipArchive(std::span<const uint8_t> bytes, std::string name_for_errors);
  ~ZipArchive();
  ZipArchive(ZipArchive&&) noexcept;
  ZipArchive& operator=(ZipArchive&&) noexcept;

  std::vector<std::string> names() const;
  // The entry's uncompressed size as the archive declares it; std::nullopt
  // when there is no such entry.
  std::optional<uint64_t> size(const std::string& name) const;
  // The entry's uncompressed bytes, its CRC-32 verified; std::nullopt when
  // there is no such entry. Throws InvalidInput when the declared size exceeds
  // `max_bytes` or what its compressed size can expand to, or on a read error.
  std::optional<std::vector<uint8_t>> read(const std::string& name, uint64_t max_bytes) const;

 private:
  std::string name_;
  zip* archive_ = nullptr;
};

}  // namespace vkdps
