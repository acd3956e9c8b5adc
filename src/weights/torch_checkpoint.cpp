// The two layouts torch.save has written (torch/serialization.py):
//
// legacy (_legacy_save): five things back to back, the first four pickles:
//   the magic number 0x1950a86a20f9469cfc6c, the protocol version 1001, a
//   sys_info dict (byte order, type sizes), the object with storages as
//   persistent ids, the sorted list of storage keys; then for each key, an
//   int64 element count and the storage's raw bytes.
// zip (_save): "<folder>/data.pkl" holds the object, "<folder>/data/<key>"
//   each storage's raw bytes, "<folder>/byteorder" (newer versions) "little".
#include "weights/torch_checkpoint.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>

#include "vkdps/error.hpp"
#include "weights/bytes.hpp"
#include "weights/half_float.hpp"

namespace vkdps {
namespace {

using pickle::Kind;
using pickle::StorageType;
using pickle::Value;

constexpr std::array<uint8_t, 10> kLegacyMagic = {0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
constexpr int64_t kLegacyProtocol = 1001;
// The object pickle of a state dict is a few hundred kilobytes at most.
constexpr uint64_t kMaxPickleBytes = uint64_t{64} << 20;
// torch.save stores a zip checkpoint's storages uncompressed, so their bytes
// add up to less than the archive; deflated ones (a user re-zipping) expand a
// few times at most. A storage may exceed what its tensors' views reach by
// this factor plus a slack (a state dict holding a slice of a tensor).
constexpr uint64_t kStorageBudgetFloor = uint64_t{256} << 20;
constexpr uint64_t kStorageBudgetPerArchiveByte = 4;
constexpr uint64_t kMaxUnviewedFactor = 4;
constexpr uint64_t kUnviewedSlackBytes = uint64_t{1} << 20;

[[noreturn]] void fail(const std::string& name, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, name + ": " + what);
}

using bytes::read_u16;
using bytes::read_u32;
using bytes::read_u64;

double element_as_double(StorageType type, const uint8_t* p) {
  switch (type) {
    case StorageType::Float:
      return std::bit_cast<float>(read_u32(p));
    case StorageType::Double:
      return std::bit_cast<double>(read_u64(p));
    case StorageType::Half:
      return half_to_float(read_u16(p));
    case StorageType::BFloat16:
      return std::bit_cast<float>(uint32_t{read_u16(p)} << 16);
    default:
      return 0;  // not reached: callers check is_floating_point
  }
}

}  // namespace

bool looks_like_torch_checkpoint(std::span<const uint8_t> bytes) {
  if (bytes.size() >= 4 && bytes[0] == 'P' && bytes[1] == 'K' && bytes[2] == 3 && bytes[3] == 4) return true;
  return bytes.size() >= 2 && bytes[0] == 0x80 && bytes[1] >= 2 && bytes[1] <= 5;
}

TorchCheckpoint::TorchCheckpoint(std::span<const uint8_t> bytes, std::string name_for_errors)
    : bytes_(bytes), name_(std::move(name_for_errors)) {
  if (!looks_like_torch_checkpoint(bytes)) {
    const bool flat = bytes.size() >= 7 && std::memcmp(bytes.data(), "VKDPSWT", 7) == 0;
    fail(name_, std::string("not a PyTorch checkpoint (neither a zip archive nor a pickle of protocol 2 or later)") +
                    (flat ? ": it is already a vkdps weights file" : ""));
  }
  if (bytes[0] == 'P') {
    read_zip();
  } else {
    read_legacy();
  }
}

void TorchCheckpoint::read_legacy() {
  unpickler_ = std::make_unique<pickle::Unpickler>(name_, pickle::PidFormat::Legacy);
  size_t pos = 0;
  const Value& magic = unpickler_->load(bytes_, pos);
  if (magic.kind != Kind::BigInt || magic.text.size() != kLegacyMagic.size() ||
      !std::equal(kLegacyMagic.begin(), kLegacyMagic.end(), reinterpret_cast<const uint8_t*>(magic.text.data()))) {
    fail(name_, "not a PyTorch checkpoint: a pickle, but without torch.save's magic number");
  }
  const Value& protocol = unpickler_->load(bytes_, pos);
  if (protocol.kind != Kind::Int || protocol.integer != kLegacyProtocol) {
    fail(name_, "unsupported legacy checkpoint protocol (expected 1001)");
  }
  const Value& sys_info = unpickler_->load(bytes_, pos);
  const Value* little_endian = sys_info.get("little_endian");
  if (!little_endian || little_endian->kind != Kind::Bool) fail(name_, "the checkpoint's sys_info has no byte order");
  if (!little_endian->boolean) fail(name_, "big-endian checkpoints are not supported");
  root_ = &unpickler_->load(bytes_, pos);
  const size_t keys_at = pos;
  const Value& keys = unpickler_->load(bytes_, pos);
  if (keys.kind != Kind::List) fail(name_, "byte " + std::to_string(keys_at) + ": the storage key list is not a list");

  const auto& declared = unpickler_->storages();
  for (const Value* key : keys.items) {
    if (key->kind != Kind::String) fail(name_, "byte " + std::to_string(keys_at) + ": a storage key is not a string");
    const auto it = declared.find(key->text);
    if (it == declared.end()) fail(name_, "storage " + key->text + " is in the key list but no tensor uses it");
    if (legacy_storages_.count(key->text)) fail(name_, "storage " + key->text + " appears twice in the key list");
    if (bytes_.size() - pos < 8)
      fail(name_, "truncated at byte " + std::to_string(pos) + " (storage " + key->text + ")");
    const uint64_t count = read_u64(bytes_.data() + pos);
    if (count != it->second.root_numel) {
      fail(name_, "byte " + std::to_string(pos) + ": storage " + key->text + " holds " + std::to_string(count) +
                      " elements, its tensors declare " + std::to_string(it->second.root_numel));
    }
    pos += 8;
    // root_numel * element size cannot overflow: the unpickler bounds it by 2^62.
    const uint64_t size = count * pickle::element_size(it->second.type);
    if (bytes_.size() - pos < size) {
      fail(name_, "truncated: storage " + key->text + " needs " + std::to_string(size) + " bytes at byte " +
                      std::to_string(pos) + ", the file has " + std::to_string(bytes_.size() - pos) + " left");
    }
    legacy_storages_.emplace(key->text, bytes_.subspan(pos, static_cast<size_t>(size)));
    pos += static_cast<size_t>(size);
  }
  for (const auto& [key, storage] : declared) {
    if (!legacy_storages_.count(key)) fail(name_, "storage " + key + " is used by a tensor but not in the file");
  }
}

void TorchCheckpoint::read_zip() {
  archive_.emplace(bytes_, name_);
  const std::vector<std::string> names = archive_->names();
  // Like torch's reader: every record lives in the folder the first one names.
  const size_t slash = names.empty() ? std::string::npos : names.front().find('/');
  if (slash == std::string::npos) fail(name_, "not a PyTorch zip checkpoint: its entries are not in a folder");
  prefix_ = names.front().substr(0, slash + 1);
  const std::string pickle_name = prefix_ + "data.pkl";
  if (const auto order = archive_->read(prefix_ + "byteorder", 16)) {
    if (std::string(order->begin(), order->end()) != "little") {
      fail(name_, "big-endian checkpoints are not supported");
    }
  }
  auto pickle_bytes = archive_->read(pickle_name, kMaxPickleBytes);
  if (!pickle_bytes) fail(name_, "not a PyTorch zip checkpoint: no " + pickle_name);
  pickle_bytes_ = std::move(*pickle_bytes);
  unpickler_ = std::make_unique<pickle::Unpickler>(name_ + ": " + pickle_name, pickle::PidFormat::Zip);
  size_t pos = 0;
  root_ = &unpickler_->load(pickle_bytes_, pos);
  if (pos != pickle_bytes_.size()) fail(name_, pickle_name + " has bytes after the pickle's STOP");
  // torch.load reads every storage the object uses, so a missing or short
  // one fails the whole file there too, not only when a tensor is needed.
  // All of this is checked against the sizes the archive declares, before
  // any storage is decompressed.
  const uint64_t budget = kStorageBudgetFloor + kStorageBudgetPerArchiveByte * bytes_.size();
  uint64_t total = 0;
  for (const auto& [key, storage] : unpickler_->storages()) {
    const std::string entry = prefix_ + "data/" + key;
    const std::optional<uint64_t> size = archive_->size(entry);
    const uint64_t element = pickle::element_size(storage.type);
    const uint64_t needed = storage.root_numel * element;
    if (!size) fail(name_, "storage " + key + " is used by a tensor but there is no " + entry);
    if (*size != needed) {
      fail(name_, entry + " has " + std::to_string(*size) + " bytes, its tensors need " + std::to_string(needed));
    }
    const uint64_t viewed = storage.used_numel * element;
    if (needed > kUnviewedSlackBytes && needed / kMaxUnviewedFactor > viewed) {
      fail(name_, entry + " holds " + std::to_string(needed) + " bytes but its tensors view only " +
                      std::to_string(viewed) + " of them; a storage more than " + std::to_string(kMaxUnviewedFactor) +
                      " times larger than its views is refused");
    }
    total += needed;
    if (total > budget) {
      fail(name_, "the storages add up to more than " + std::to_string(budget >> 20) + " MiB (" +
                      std::to_string(kStorageBudgetFloor >> 20) + " MiB + " +
                      std::to_string(kStorageBudgetPerArchiveByte) +
                      " bytes per archive byte), more than a checkpoint of this size can hold; refused before "
                      "decompressing " +
                      entry);
    }
  }
}

std::span<const uint8_t> TorchCheckpoint::storage_bytes(const pickle::StorageRef& storage) const {
  std::span<const uint8_t> root;
  const uint64_t root_size = storage.root_numel * pickle::element_size(storage.type);
  if (archive_) {
    auto it = zip_storages_.find(storage.key);
    if (it == zip_storages_.end()) {
      const std::string entry = prefix_ + "data/" + storage.key;
      // read_zip() checked that the entry exists with this size.
      auto data = archive_->read(entry, root_size);
      if (!data || data->size() != root_size) fail(name_, entry + " cannot be read");
      it = zip_storages_.emplace(storage.key, std::move(*data)).first;
    }
    root = it->second;
  } else {
    root = legacy_storages_.at(storage.key);
  }
  const size_t element = pickle::element_size(storage.type);
  return root.subspan(static_cast<size_t>(storage.view_offset * element), static_cast<size_t>(storage.numel * element));
}

void TorchCheckpoint::values(const pickle::TensorRef& tensor, const std::string& key_for_errors,
                             std::vector<double>& out) const {
  const pickle::StorageRef& storage = tensor.storage->storage;
  if (!pickle::is_floating_point(storage.type)) {
    fail(name_, key_for_errors + " is a " + pickle::storage_name(storage.type) + " tensor, not floating point");
  }
  const std::span<const uint8_t> data = storage_bytes(storage);
  const size_t element = pickle::element_size(storage.type);
  // A view with zero strides can claim far more elements than its storage
  // has; a checkpoint's real tensors never hold more elements than the file
  // has bytes, so that bounds the allocation.
  uint64_t count = 1;
  for (const int64_t dim : tensor.shape) {
    if (dim != 0 && count > bytes_.size() / static_cast<uint64_t>(dim)) {
      fail(name_, key_for_errors + " has more elements than the file has bytes");
    }
    count *= static_cast<uint64_t>(dim);
  }
  out.resize(static_cast<size_t>(count));
  if (count == 0) return;
  // Walk the view in C order with an odometer over the dimensions; the
  // unpickler checked that every index it reaches lies inside the storage.
  const size_t rank = tensor.shape.size();
  std::vector<int64_t> index(rank, 0);
  uint64_t at = tensor.offset;
  for (uint64_t n = 0; n < count; ++n) {
    out[n] = element_as_double(storage.type, data.data() + at * element);
    for (size_t d = rank; d-- > 0;) {
      if (++index[d] < tensor.shape[d]) {
        at += static_cast<uint64_t>(tensor.strides[d]);
        break;
      }
      at -= static_cast<uint64_t>(tensor.strides[d]) * static_cast<uint64_t>(tensor.shape[d] - 1);
      index[d] = 0;
    }
  }
}

}  // namespace vkdps
