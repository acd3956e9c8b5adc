// PyTorch checkpoints (torch.save files) read without Python and without
// running anything they contain: the zip format of PyTorch >= 1.6 and the
// legacy format of PyTorch 0.4 - 1.5 (the released DPSNet checkpoint's).
// The object they hold goes through the restricted unpickler, so a file that
// would run code under torch.load is refused before any storage is read.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "weights/pickle_reader.hpp"
#include "weights/zip_archive.hpp"

namespace vkdps {

// By content, not by name: a zip archive or a pickle of protocol 2 and up.
bool looks_like_torch_checkpoint(std::span<const uint8_t> bytes);

class TorchCheckpoint {
 public:
  // Parses the object and locates every storage. `bytes` must outlive the
  // checkpoint. Throws vkdps::Error(InvalidInput, "<name_for_errors>: ...").
  TorchCheckpoint(std::span<const uint8_t> bytes, std::string name_for_errors);

  // What torch.load would return, as plain values.
  const pickle::Value& root() const { return *root_; }

  // A floating-point tensor's values in C order, converted exactly to double,
  // into `out` (replacing its contents; its capacity is reused, which spares
  // the page faults of a fresh buffer per tensor). Strides and the storage
  // offset are honoured. Throws InvalidInput when its storage is not floating
  // point or cannot be read.
  void values(const pickle::TensorRef& tensor, const std::string& key_for_errors, std::vector<double>& out) const;

 private:
  void read_legacy();
  void read_zip();
  // The bytes of the storage view a tensor uses, element 0 first.
  std::span<const uint8_t> storage_bytes(const pickle::StorageRef& storage) const;

  std::span<const uint8_t> bytes_;
  std::string name_;
  std::unique_ptr<pickle::Unpickler> unpickler_;
  const pickle::Value* root_ = nullptr;
  // Legacy: every root storage's bytes inside `bytes_`, by key.
  std::map<std::string, std::span<const uint8_t>> legacy_storages_;
  // Zip: the archive, its folder prefix and the storages read so far.
  std::optional<ZipArchive> archive_;
  std::string prefix_;
  std::vector<uint8_t> pickle_bytes_;
  mutable std::map<std::string, std::vector<uint8_t>> zip_storages_;
};

}  // namespace vkdps
