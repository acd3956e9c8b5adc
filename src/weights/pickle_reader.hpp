// A restricted unpickler for PyTorch state dicts. It never runs code: it
// builds a tree of plain values, and the only globals it accepts are the
// handful a checkpoint of tensors needs (collections.OrderedDict, torch's
// tensor and parameter rebuild functions, torch.*Storage types, set and
// frozenset). Any other global, and any call, instantiation or BUILD on
// something that is not one of those, is refused with vkdps::Error naming the
// global and the byte offset, the moment the opcode is read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <span>
#include <string>
#include <vector>

namespace vkdps::pickle {

// torch.*Storage element types, as the storage globals name them.
enum class StorageType : uint8_t { Float, Double, Half, BFloat16, Long, Int, Short, Char, Byte, Bool };

size_t element_size(StorageType type);
bool is_floating_point(StorageType type);
const char* storage_name(StorageType type);  // "FloatStorage", ...

struct Value;

enum class Kind : uint8_t {
  None,
  Bool,
  Int,     // fits int64
  BigInt,  // does not; `text` holds its little-endian two's complement bytes
  Float,
  String,  // str (and Python 2 str, which torch.load decodes as UTF-8)
  Bytes,
  Tuple,
  List,
  Set,
  Dict,     // dict and OrderedDict; `items` alternates key, value in insertion order
  Global,   // an allow-listed global that was not called (a storage type, say)
  Storage,  // a persistent id: a storage of the checkpoint
  Tensor,   // the result of torch._utils._rebuild_tensor{,_v2} or _rebuild_parameter
};

const char* kind_name(Kind kind);

// A storage of the checkpoint, as a persistent id declared it. The legacy
// format can hand out a view of a larger root storage (view_offset, numel in
// elements); otherwise the view is the whole storage.
struct StorageRef {
  std::string key;  // the root storage's key: "0", "94312"...
  StorageType type = StorageType::Float;
  uint64_t root_numel = 0;
  uint64_t view_offset = 0;
  uint64_t numel = 0;
  // One past the highest root element any tensor's view reaches.
  uint64_t used_numel = 0;
};

struct TensorRef {
  const Value* storage = nullptr;  // Kind::Storage
  uint64_t offset = 0;             // in elements, into the storage view
  std::vector<int64_t> shape;
  std::vector<int64_t> strides;  // in elements; never negative
};

struct Value {
  Kind kind = Kind::None;
  bool boolean = false;
  int64_t integer = 0;
  double real = 0;
  std::string text;                 // String, Bytes, BigInt bytes, Global "module.name"
  std::vector<const Value*> items;  // Tuple, List, Set, Dict (key, value, key, value...)
  int global = -1;                  // Global: index into the allow-list
  StorageRef storage;
  TensorRef tensor;

  // Dict lookup by string key; nullptr when absent.
  const Value* get(const std::string& key) const;
};

// Which persistent-id layout BINPERSID expects: the legacy format's
// ('storage', type, key, location, numel, view_metadata) or the zip format's
// ('storage', type, key, location, numel).
enum class PidFormat { Legacy, Zip };

// Owns every value of the pickles read through it; the values live as long as
// the arena (they may point at each other, even in cycles).
class Unpickler {
 public:
  // `name_for_errors` starts every message ("ckpt.pth", "ckpt.pth: archive/data.pkl").
  Unpickler(std::string name_for_errors, PidFormat pid_format);

  // Reads one pickle starting at `bytes[pos]`, which is left just after its
  // STOP. Messages give offsets into `bytes`. Throws vkdps::Error(InvalidInput).
  const Value& load(std::span<const uint8_t> bytes, size_t& pos);

  // Every storage a persistent id declared, by key.
  const std::map<std::string, StorageRef>& storages() const { return storages_; }

 private:
  class Machine;

  std::string name_;
  PidFormat pid_format_;
  std::deque<Value> arena_;
  size_t pushes_ = 0;           // across all pickles, for the memory bound
  uint64_t bytes_read_ = 0;     // pickle bytes of the loads finished so far
  uint64_t bytes_charged_ = 0;  // memory materialised, against the budget
  std::map<std::string, StorageRef> storages_;
};

}  // namespace vkdps::pickle
