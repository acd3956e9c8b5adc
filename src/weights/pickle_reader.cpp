// The pickle virtual machine, restricted to what torch.save writes for a
// state dict with protocol 2 and up (pickletools documents the opcodes). No
// opcode can reach Python: GLOBAL and STACK_GLOBAL resolve against a fixed
// allow-list, REDUCE can only "call" one of its entries (each implemented
// here as building a plain value), and everything that would instantiate or
// mutate arbitrary objects is refused.
#include "weights/pickle_reader.hpp"

#include <array>
#include <bit>
#include <cstring>
#include <limits>
#include <unordered_map>
#include <utility>

#include "util/text.hpp"
#include "vkdps/error.hpp"

namespace vkdps::pickle {
namespace {

// A state dict has a few values per tensor; these bounds only stop hostile
// inputs from turning each input byte into much more memory than it costs.
constexpr size_t kMaxValues = size_t{1} << 21;
constexpr size_t kMaxPushes = size_t{1} << 24;
// The memory budget: a floor, plus what a pickle byte can honestly cost (a
// one-byte opcode such as EMPTY_LIST makes one Value); only values re-used
// through the memo can cost more, and those are what the budget stops.
constexpr uint64_t kBudgetFloor = uint64_t{64} << 20;
constexpr uint64_t kBudgetPerPickleByte = 2 * sizeof(Value);
// What a hash-map entry costs beyond its key: node, bucket and value.
constexpr uint64_t kMapEntryBytes = 64;

enum class Callable : uint8_t {
  OrderedDict,
  Set,
  FrozenSet,
  RebuildTensor,          // torch._utils._rebuild_tensor(storage, offset, size, stride)
  RebuildTensorV2,        // ... (storage, offset, size, stride, requires_grad, hooks[, metadata])
  RebuildParameter,       // torch._utils._rebuild_parameter(data, requires_grad, hooks)
  RebuildParameterState,  // ... _rebuild_parameter_with_state(data, requires_grad, hooks, state)
  StorageTypeGlobal,      // torch.FloatStorage, ...: named in persistent ids, never called
};

struct AllowedGlobal {
  const char* module;
  const char* name;
  Callable callable;
  StorageType storage = StorageType::Float;  // StorageTypeGlobal only
};

constexpr std::array kAllowed = {
    AllowedGlobal{"collections", "OrderedDict", Callable::OrderedDict},
    AllowedGlobal{"builtins", "set", Callable::Set},
    AllowedGlobal{"__builtin__", "set", Callable::Set},
    AllowedGlobal{"builtins", "frozenset", Callable::FrozenSet},
    AllowedGlobal{"__builtin__", "frozenset", Callable::FrozenSet},
    AllowedGlobal{"torch._utils", "_rebuild_tensor", Callable::RebuildTensor},
    AllowedGlobal{"torch._utils", "_rebuild_tensor_v2", Callable::RebuildTensorV2},
    AllowedGlobal{"torch._utils", "_rebuild_parameter", Callable::RebuildParameter},
    AllowedGlobal{"torch._utils", "_rebuild_parameter_with_state", Callable::RebuildParameterState},
    AllowedGlobal{"torch", "FloatStorage", Callable::StorageTypeGlobal, StorageType::Float},
    AllowedGlobal{"torch", "DoubleStorage", Callable::StorageTypeGlobal, StorageType::Double},
    AllowedGlobal{"torch", "HalfStorage", Callable::StorageTypeGlobal, StorageType::Half},
    AllowedGlobal{"torch", "BFloat16Storage", Callable::StorageTypeGlobal, StorageType::BFloat16},
    AllowedGlobal{"torch", "LongStorage", Callable::StorageTypeGlobal, StorageType::Long},
    AllowedGlobal{"torch", "IntStorage", Callable::StorageTypeGlobal, StorageType::Int},
    AllowedGlobal{"torch", "ShortStorage", Callable::StorageTypeGlobal, StorageType::Short},
    AllowedGlobal{"torch", "CharStorage", Callable::StorageTypeGlobal, StorageType::Char},
    AllowedGlobal{"torch", "ByteStorage", Callable::StorageTypeGlobal, StorageType::Byte},
    AllowedGlobal{"torch", "BoolStorage", Callable::StorageTypeGlobal, StorageType::Bool},
};

// How much of a module, name or storage key a message shows.
constexpr size_t kShownChars = 200;

}  // namespace

size_t element_size(StorageType type) {
  switch (type) {
    case StorageType::Double:
    case StorageType::Long:
      return 8;
    case StorageType::Float:
    case StorageType::Int:
      return 4;
    case StorageType::Half:
    case StorageType::BFloat16:
    case StorageType::Short:
      return 2;
    case StorageType::Char:
    case StorageType::Byte:
    case StorageType::Bool:
      return 1;
  }
  return 1;
}

bool is_floating_point(StorageType type) {
  return type == StorageType::Float || type == StorageType::Double || type == StorageType::Half ||
         type == StorageType::BFloat16;
}

const char* storage_name(StorageType type) {
  for (const AllowedGlobal& allowed : kAllowed) {
    if (allowed.callable == Callable::StorageTypeGlobal && allowed.storage == type) return allowed.name;
  }
  return "Storage";
}

const char* kind_name(Kind kind) {
  switch (kind) {
    case Kind::None:
      return "None";
    case Kind::Bool:
      return "bool";
    case Kind::Int:
    case Kind::BigInt:
      return "int";
    case Kind::Float:
      return "float";
    case Kind::String:
      return "str";
    case Kind::Bytes:
      return "bytes";
    case Kind::Tuple:
      return "tuple";
    case Kind::List:
      return "list";
    case Kind::Set:
      return "set";
    case Kind::Dict:
      return "dict";
    case Kind::Global:
      return "global";
    case Kind::Storage:
      return "storage";
    case Kind::Tensor:
      return "tensor";
  }
  return "value";
}

const Value* Value::get(const std::string& key) const {
  if (kind != Kind::Dict) return nullptr;
  for (size_t i = 0; i + 1 < items.size(); i += 2) {
    if (items[i]->kind == Kind::String && items[i]->text == key) return items[i + 1];
  }
  return nullptr;
}

// One run of the machine over one pickle: its stack, marks and memo.
//
// Memory: every byte the machine materialises (values, their text, their item
// lists, memo and dict-index entries) is charged against a budget that grows
// with the pickle bytes read, so no sequence of opcodes, however it re-uses
// memoised values, turns a small file into much more memory than it costs.
class Unpickler::Machine {
 public:
  Machine(Unpickler& owner, std::span<const uint8_t> bytes, size_t pos)
      : owner_(owner), bytes_(bytes), pos_(pos), start_(pos) {}

  const Value& run(size_t& end) {
    if (pos_ >= bytes_.size() || bytes_[pos_] != 0x80) {
      at_ = pos_;
      fail("not a pickle of protocol 2 or later (no PROTO opcode)");
    }
    while (true) {
      at_ = pos_;
      const uint8_t op = take_u8("opcode");
      if (op == '.') {  // STOP
        if (stack_.size() != 1 || !marks_.empty()) fail("STOP with " + std::to_string(stack_.size()) + " values left");
        end = pos_;
        owner_.bytes_read_ += pos_ - start_;
        return *stack_.back();
      }
      if (!(framing(op) || stack_op(op) || scalar(op) || text(op) || container(op) || memo(op) || call_op(op))) {
        refuse(op);
      }
    }
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(ErrorCode::InvalidInput, owner_.name_ + ": byte " + std::to_string(at_) + ": " + what);
  }

  // --- The byte budget -----------------------------------------------------

  void charge(uint64_t bytes) {
    owner_.bytes_charged_ += bytes;
    const uint64_t read = owner_.bytes_read_ + (pos_ - start_);
    const uint64_t budget = kBudgetFloor + kBudgetPerPickleByte * read;
    if (owner_.bytes_charged_ > budget) {
      fail("the pickle's values need more than " + std::to_string(budget >> 20) + " MiB of memory after " +
           std::to_string(read) + " pickle bytes (the budget is " + std::to_string(kBudgetFloor >> 20) + " MiB + " +
           std::to_string(kBudgetPerPickleByte) +
           " bytes per pickle byte; a checkpoint needs far less, so re-used memoised values are the likely cause)");
    }
  }

  // --- Reading operands, never past the end -------------------------------

  void need(uint64_t count, const char* what) const {
    if (bytes_.size() - pos_ < count) fail(std::string("truncated pickle (") + what + ")");
  }
  uint8_t take_u8(const char* what) {
    need(1, what);
    return bytes_[pos_++];
  }
  uint64_t take_le(size_t count, const char* what) {
    need(count, what);
    uint64_t value = 0;
    for (size_t i = 0; i < count; ++i) value |= uint64_t{bytes_[pos_ + i]} << (8 * i);
    pos_ += count;
    return value;
  }
  std::string take_bytes(uint64_t count, const char* what) {
    need(count, what);  // before allocating: the length comes from the file
    std::string out(reinterpret_cast<const char*>(bytes_.data() + pos_), static_cast<size_t>(count));
    pos_ += static_cast<size_t>(count);
    return out;
  }
  std::string take_line(const char* what) {
    const auto* begin = bytes_.data() + pos_;
    const auto* newline = static_cast<const uint8_t*>(std::memchr(begin, '\n', bytes_.size() - pos_));
    if (!newline) fail(std::string("truncated pickle (") + what + ")");
    std::string out(reinterpret_cast<const char*>(begin), static_cast<size_t>(newline - begin));
    pos_ += out.size() + 1;
    return out;
  }

  // --- Values, the only places memory is charged ---------------------------

  Value* make(Kind kind) {
    if (owner_.arena_.size() >= kMaxValues) fail("more than " + std::to_string(kMaxValues) + " values");
    charge(sizeof(Value));
    Value& value = owner_.arena_.emplace_back();
    value.kind = kind;
    return &value;
  }
  Value* make_text(Kind kind, std::string text) {
    charge(text.size());
    Value* v = make(kind);
    v->text = std::move(text);
    return v;
  }
  Value* make_container(Kind kind, std::vector<const Value*> items) {
    charge(items.size() * sizeof(const Value*));
    Value* v = make(kind);
    v->items = std::move(items);
    return v;
  }
  void append(Value* container, std::span<const Value* const> items) {
    charge(items.size() * sizeof(const Value*));
    container->items.insert(container->items.end(), items.begin(), items.end());
  }
  void set_item(Value* dict, const Value* key, const Value* value) {
    // A repeated key replaces the value in place, as a Python dict does.
    if (key->kind == Kind::String) {
      auto [index, new_index] = dict_index_.try_emplace(dict);
      if (new_index) charge(kMapEntryBytes);
      const auto [it, inserted] = index->second.emplace(key->text, dict->items.size());
      if (!inserted) {
        dict->items[it->second + 1] = value;
        return;
      }
      charge(kMapEntryBytes + key->text.size());
    }
    const Value* pair[] = {key, value};
    append(dict, pair);
  }

  // --- The stack -----------------------------------------------------------

  void push(const Value* value) {
    if (++owner_.pushes_ > kMaxPushes) fail("more than " + std::to_string(kMaxPushes) + " stack operations");
    if (stack_.size() == stack_high_) {
      charge(sizeof(const Value*));
      ++stack_high_;
    }
    stack_.push_back(value);
  }
  const Value* pop() {
    if (stack_.size() <= stack_floor()) fail("stack underflow");
    const Value* value = stack_.back();
    stack_.pop_back();
    return value;
  }
  const Value* top() const {
    if (stack_.size() <= stack_floor()) fail("stack underflow");
    return stack_.back();
  }
  size_t stack_floor() const { return marks_.empty() ? 0 : marks_.back(); }
  // The values pushed since the last MARK, which is removed.
  std::vector<const Value*> pop_mark() {
    if (marks_.empty()) fail("no MARK to pop to");
    const size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<const Value*> items(stack_.begin() + static_cast<std::ptrdiff_t>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }
  // Containers are only ever mutated while their opcodes build them; values
  // handed out stay const.
  Value* mutable_value(const Value* value) { return const_cast<Value*>(value); }
  Value* on_stack(Kind kind, const char* op) {
    const Value* target = top();
    if (target->kind != kind) {
      fail(std::string(op) + " on a " + kind_name(target->kind) + ", not a " + kind_name(kind));
    }
    return mutable_value(target);
  }

  void push_int(int64_t value) {
    Value* v = make(Kind::Int);
    v->integer = value;
    push(v);
  }

  // Python's long encoding: little-endian two's complement of `count` bytes.
  void push_long(uint64_t count) {
    std::string raw = take_bytes(count, "long");
    if (count > 8) {
      push(make_text(Kind::BigInt, std::move(raw)));
      return;
    }
    uint64_t value = 0;
    for (size_t i = 0; i < raw.size(); ++i) value |= uint64_t{static_cast<uint8_t>(raw[i])} << (8 * i);
    if (count > 0 && count < 8 && (static_cast<uint8_t>(raw.back()) & 0x80u)) value |= ~uint64_t{0} << (8 * count);
    push_int(static_cast<int64_t>(value));
  }

  // --- Globals and calls ---------------------------------------------------

  const Value* resolve_global(const std::string& module, const std::string& name) {
    for (size_t i = 0; i < kAllowed.size(); ++i) {
      if (module == kAllowed[i].module && name == kAllowed[i].name) {
        Value* v = make_text(Kind::Global, module + "." + name);
        v->global = static_cast<int>(i);
        return v;
      }
    }
    fail("the pickle references the global " + printable(module, kShownChars) + "." + printable(name, kShownChars) +
         ", which a checkpoint may not use (only tensors, storages and plain containers are allowed); refused "
         "without running anything");
  }

  const AllowedGlobal& callable_of(const Value* callee, const char* op) {
    if (callee->kind != Kind::Global) {
      fail(std::string(op) + " on a " + kind_name(callee->kind) + ", which is not an allowed callable");
    }
    return kAllowed[static_cast<size_t>(callee->global)];
  }

  static bool is_int_tuple(const Value* value) {
    if (value->kind != Kind::Tuple) return false;
    for (const Value* item : value->items) {
      if (item->kind != Kind::Int) return false;
    }
    return true;
  }

  // What torch.Tensor.set_ checks: a view that stays inside its storage.
  const Value* rebuild_tensor(const std::vector<const Value*>& args, const std::string& who) {
    const Value* storage = args[0];
    if (storage->kind != Kind::Storage) fail(who + ": argument 1 is a " + kind_name(storage->kind) + ", not a storage");
    if (args[1]->kind != Kind::Int || args[1]->integer < 0) fail(who + ": the storage offset is not an int >= 0");
    if (!is_int_tuple(args[2]) || !is_int_tuple(args[3]) || args[2]->items.size() != args[3]->items.size()) {
      fail(who + ": size and stride are not tuples of ints of the same length");
    }
    const size_t rank = args[2]->items.size();
    charge(2 * rank * sizeof(int64_t));
    Value* tensor = make(Kind::Tensor);
    TensorRef& ref = tensor->tensor;
    ref.storage = storage;
    ref.offset = static_cast<uint64_t>(args[1]->integer);
    uint64_t last = ref.offset;  // highest element index the view touches
    bool empty = false;
    for (size_t d = 0; d < rank; ++d) {
      const int64_t size = args[2]->items[d]->integer;
      const int64_t stride = args[3]->items[d]->integer;
      if (size < 0 || stride < 0) fail(who + ": negative size or stride in dimension " + std::to_string(d));
      ref.shape.push_back(size);
      ref.strides.push_back(stride);
      if (size == 0) empty = true;
      const auto extent = static_cast<unsigned __int128>(static_cast<uint64_t>(size - (size > 0 ? 1 : 0))) *
                          static_cast<uint64_t>(stride);
      if (extent > std::numeric_limits<uint64_t>::max() - last) fail(who + ": the view's extent overflows");
      last += static_cast<uint64_t>(extent);
    }
    if (empty) return tensor;
    const StorageRef& view = storage->storage;
    if (last >= view.numel) {
      fail(who + ": the view (offset " + std::to_string(ref.offset) + ") reaches element " + std::to_string(last) +
           " of a storage of " + std::to_string(view.numel) + " elements");
    }
    uint64_t& used = owner_.storages_.at(view.key).used_numel;
    used = std::max(used, view.view_offset + last + 1);
    return tensor;
  }

  const Value* call(const Value* callee, const Value* args, const char* op) {
    const AllowedGlobal& allowed = callable_of(callee, op);
    const std::string who = std::string(op) + " of " + callee->text;
    if (args->kind != Kind::Tuple) fail(who + ": the arguments are a " + kind_name(args->kind) + ", not a tuple");
    const std::vector<const Value*>& a = args->items;
    switch (allowed.callable) {
      case Callable::OrderedDict:
        if (!a.empty()) fail(who + ": expected no arguments");
        return make(Kind::Dict);
      case Callable::Set:
      case Callable::FrozenSet:
        // How protocols 2 and 3 pickle a set: set([items]).
        if (a.size() > 1 || (a.size() == 1 && a[0]->kind != Kind::List)) fail(who + ": expected one list");
        return make_container(Kind::Set, a.empty() ? std::vector<const Value*>{} : a[0]->items);
      case Callable::RebuildTensor:
        if (a.size() != 4) fail(who + ": expected 4 arguments, got " + std::to_string(a.size()));
        return rebuild_tensor(a, who);
      case Callable::RebuildTensorV2:
        if (a.size() != 6 && a.size() != 7) fail(who + ": expected 6 or 7 arguments, got " + std::to_string(a.size()));
        return rebuild_tensor(a, who);
      case Callable::RebuildParameter:
      case Callable::RebuildParameterState: {
        const size_t expected = allowed.callable == Callable::RebuildParameter ? 3 : 4;
        if (a.size() != expected) fail(who + ": expected " + std::to_string(expected) + " arguments");
        if (a[0]->kind != Kind::Tensor) fail(who + ": argument 1 is a " + kind_name(a[0]->kind) + ", not a tensor");
        return a[0];  // a Parameter is its data here
      }
      case Callable::StorageTypeGlobal:
        break;
    }
    fail(op + std::string(" on ") + callee->text + ", which is not callable in a checkpoint");
  }

  // --- Persistent ids: the storages ----------------------------------------

  const Value* persistent_load(const Value* pid) {
    const size_t fields = owner_.pid_format_ == PidFormat::Legacy ? 6 : 5;
    const char* format = owner_.pid_format_ == PidFormat::Legacy ? "legacy" : "zip";
    if (pid->kind != Kind::Tuple || pid->items.size() != fields || pid->items[0]->kind != Kind::String ||
        pid->items[0]->text != "storage") {
      fail(std::string("persistent id is not a ('storage', ...) tuple of ") + std::to_string(fields) +
           " fields as the " + format + " format writes");
    }
    const std::vector<const Value*>& f = pid->items;
    if (f[1]->kind != Kind::Global ||
        kAllowed[static_cast<size_t>(f[1]->global)].callable != Callable::StorageTypeGlobal) {
      fail("persistent id names a " + std::string(kind_name(f[1]->kind)) + ", not a torch storage type");
    }
    if (f[2]->kind != Kind::String || f[4]->kind != Kind::Int || f[4]->integer < 0) {
      fail("persistent id has no string key or no element count >= 0");
    }
    StorageRef ref;
    ref.key = f[2]->text;
    ref.type = kAllowed[static_cast<size_t>(f[1]->global)].storage;
    ref.root_numel = static_cast<uint64_t>(f[4]->integer);
    if (ref.root_numel > (uint64_t{1} << 62) / element_size(ref.type))
      fail("storage " + printable(ref.key, kShownChars) + " is too large");
    ref.numel = ref.root_numel;
    if (fields == 6 && f[5]->kind != Kind::None) {
      // (view_key, offset, view_size): a slice of the root storage.
      const Value* view = f[5];
      if (view->kind != Kind::Tuple || view->items.size() != 3 || view->items[0]->kind != Kind::String ||
          view->items[1]->kind != Kind::Int || view->items[2]->kind != Kind::Int || view->items[1]->integer < 0 ||
          view->items[2]->integer < 0) {
        fail("persistent id has malformed view metadata");
      }
      ref.view_offset = static_cast<uint64_t>(view->items[1]->integer);
      ref.numel = static_cast<uint64_t>(view->items[2]->integer);
      if (ref.view_offset > ref.root_numel || ref.numel > ref.root_numel - ref.view_offset) {
        fail("storage view " + printable(view->items[0]->text, kShownChars) + " lies outside storage " +
             printable(ref.key, kShownChars));
      }
    }
    const auto [it, inserted] = owner_.storages_.emplace(ref.key, ref);
    if (inserted) charge(kMapEntryBytes + ref.key.size());
    if (!inserted && (it->second.type != ref.type || it->second.root_numel != ref.root_numel)) {
      fail("storage " + printable(ref.key, kShownChars) + " is declared twice with different types or sizes");
    }
    charge(ref.key.size());
    Value* storage = make(Kind::Storage);
    storage->storage = std::move(ref);
    return storage;
  }

  // --- The opcodes, one handler per family; each returns false for an opcode
  // that is not of its family.

  bool framing(uint8_t op) {
    switch (op) {
      case 0x80: {  // PROTO
        const uint8_t protocol = take_u8("protocol");
        if (protocol < 2 || protocol > 5) fail("unsupported pickle protocol " + std::to_string(protocol));
        return true;
      }
      case 0x95:  // FRAME: only a read-ahead hint
        take_le(8, "frame length");
        return true;
      default:
        return false;
    }
  }

  bool stack_op(uint8_t op) {
    switch (op) {
      case '(':  // MARK
        if (marks_.size() == marks_high_) {
          charge(sizeof(size_t));
          ++marks_high_;
        }
        marks_.push_back(stack_.size());
        return true;
      case '0':  // POP
        pop();
        return true;
      case '1':  // POP_MARK
        pop_mark();
        return true;
      case '2':  // DUP
        push(top());
        return true;
      default:
        return false;
    }
  }

  bool scalar(uint8_t op) {
    switch (op) {
      case 'N':
        push(&kNone);
        return true;
      case 0x88:
        push(&kTrue);
        return true;
      case 0x89:
        push(&kFalse);
        return true;
      case 'J':  // BININT
        push_int(static_cast<int32_t>(static_cast<uint32_t>(take_le(4, "int"))));
        return true;
      case 'K':  // BININT1
        push_int(take_u8("int"));
        return true;
      case 'M':  // BININT2
        push_int(static_cast<int64_t>(take_le(2, "int")));
        return true;
      case 0x8a:  // LONG1
        push_long(take_u8("long length"));
        return true;
      case 0x8b: {  // LONG4
        const auto length = static_cast<int32_t>(static_cast<uint32_t>(take_le(4, "long length")));
        if (length < 0) fail("negative long length");
        push_long(static_cast<uint64_t>(length));
        return true;
      }
      case 'G': {  // BINFLOAT, big-endian
        need(8, "float");
        uint64_t bits = 0;
        for (int i = 0; i < 8; ++i) bits = (bits << 8) | bytes_[pos_ + i];
        pos_ += 8;
        Value* v = make(Kind::Float);
        v->real = std::bit_cast<double>(bits);
        push(v);
        return true;
      }
      default:
        return false;
    }
  }

  bool text(uint8_t op) {
    Kind kind = Kind::String;
    uint64_t length = 0;
    switch (op) {
      case 'X':  // BINUNICODE
        length = take_le(4, "string length");
        break;
      case 0x8c:  // SHORT_BINUNICODE
      case 'U':   // SHORT_BINSTRING
        length = take_u8("string length");
        break;
      case 0x8d:  // BINUNICODE8
        length = take_le(8, "string length");
        break;
      case 'T': {  // BINSTRING (Python 2 str; torch.load decodes it as text)
        const auto signed_length = static_cast<int32_t>(static_cast<uint32_t>(take_le(4, "string length")));
        if (signed_length < 0) fail("negative string length");
        length = static_cast<uint64_t>(signed_length);
        break;
      }
      case 'B':  // BINBYTES
        kind = Kind::Bytes;
        length = take_le(4, "bytes length");
        break;
      case 'C':  // SHORT_BINBYTES
        kind = Kind::Bytes;
        length = take_u8("bytes length");
        break;
      case 0x8e:  // BINBYTES8
        kind = Kind::Bytes;
        length = take_le(8, "bytes length");
        break;
      default:
        return false;
    }
    push(make_text(kind, take_bytes(length, kind == Kind::String ? "string" : "bytes")));
    return true;
  }

  bool container(uint8_t op) { return tuple_op(op) || list_op(op) || dict_op(op) || set_op(op); }

  bool tuple_op(uint8_t op) {
    switch (op) {
      case ')':
        push(make_container(Kind::Tuple, {}));
        return true;
      case 't':
        push(make_container(Kind::Tuple, pop_mark()));
        return true;
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        const size_t count = op - 0x84u;
        if (stack_.size() < stack_floor() + count) fail("stack underflow");
        std::vector<const Value*> items(stack_.end() - static_cast<std::ptrdiff_t>(count), stack_.end());
        stack_.resize(stack_.size() - count);
        push(make_container(Kind::Tuple, std::move(items)));
        return true;
      }
      default:
        return false;
    }
  }

  bool list_op(uint8_t op) {
    switch (op) {
      case ']':
        push(make(Kind::List));
        return true;
      case 'l':  // LIST
        push(make_container(Kind::List, pop_mark()));
        return true;
      case 'a': {  // APPEND
        const Value* item = pop();
        append(on_stack(Kind::List, "APPEND"), std::span(&item, 1));
        return true;
      }
      case 'e': {  // APPENDS
        const std::vector<const Value*> items = pop_mark();
        append(on_stack(Kind::List, "APPENDS"), items);
        return true;
      }
      default:
        return false;
    }
  }

  bool dict_op(uint8_t op) {
    switch (op) {
      case '}':
        push(make(Kind::Dict));
        return true;
      case 'd': {  // DICT
        const std::vector<const Value*> items = pop_mark();
        if (items.size() % 2) fail("DICT with an odd number of items");
        Value* dict = make(Kind::Dict);
        for (size_t i = 0; i < items.size(); i += 2) set_item(dict, items[i], items[i + 1]);
        push(dict);
        return true;
      }
      case 's': {  // SETITEM
        const Value* value = pop();
        const Value* key = pop();
        set_item(on_stack(Kind::Dict, "SETITEM"), key, value);
        return true;
      }
      case 'u': {  // SETITEMS
        const std::vector<const Value*> items = pop_mark();
        if (items.size() % 2) fail("SETITEMS with an odd number of items");
        Value* dict = on_stack(Kind::Dict, "SETITEMS");
        for (size_t i = 0; i < items.size(); i += 2) set_item(dict, items[i], items[i + 1]);
        return true;
      }
      default:
        return false;
    }
  }

  bool set_op(uint8_t op) {
    switch (op) {
      case 0x8f:  // EMPTY_SET
        push(make(Kind::Set));
        return true;
      case 0x90: {  // ADDITEMS
        const std::vector<const Value*> items = pop_mark();
        append(on_stack(Kind::Set, "ADDITEMS"), items);
        return true;
      }
      case 0x91:  // FROZENSET
        push(make_container(Kind::Set, pop_mark()));
        return true;
      default:
        return false;
    }
  }

  bool memo(uint8_t op) {
    switch (op) {
      case 'q':  // BINPUT
        memo_put(take_u8("memo index"));
        return true;
      case 'r':  // LONG_BINPUT
        memo_put(take_le(4, "memo index"));
        return true;
      case 0x94:  // MEMOIZE
        memo_put(memo_.size());
        return true;
      case 'h':  // BINGET
        memo_get(take_u8("memo index"));
        return true;
      case 'j':  // LONG_BINGET
        memo_get(take_le(4, "memo index"));
        return true;
      default:
        return false;
    }
  }
  void memo_put(uint64_t index) {
    const auto [it, inserted] = memo_.insert_or_assign(index, top());
    if (inserted) charge(kMapEntryBytes);
  }
  void memo_get(uint64_t index) {
    const auto it = memo_.find(index);
    if (it == memo_.end()) fail("memo entry " + std::to_string(index) + " was never stored");
    push(it->second);
  }

  // Globals, calls and persistent ids: where a pickle could reach code.
  bool call_op(uint8_t op) {
    switch (op) {
      case 'c': {  // GLOBAL "module\nname\n"
        const std::string module = take_line("global module");
        const std::string name = take_line("global name");
        push(resolve_global(module, name));
        return true;
      }
      case 0x93: {  // STACK_GLOBAL
        const Value* name = pop();
        const Value* module = pop();
        if (module->kind != Kind::String || name->kind != Kind::String) fail("STACK_GLOBAL without two strings");
        push(resolve_global(module->text, name->text));
        return true;
      }
      case 'R': {  // REDUCE
        const Value* args = pop();
        const Value* callee = pop();
        push(call(callee, args, "REDUCE"));
        return true;
      }
      case 'b':  // BUILD
        pop();   // the state
        // An OrderedDict state dict carries `_metadata` as an attribute;
        // setting attributes on a plain value changes nothing here.
        on_stack(Kind::Dict, "BUILD");
        return true;
      case 'Q':  // BINPERSID
        push(persistent_load(pop()));
        return true;
      default:
        return false;
    }
  }

  // Everything that would instantiate or mutate arbitrary objects, and the
  // opcodes torch.save never writes.
  [[noreturn]] void refuse(uint8_t op) {
    switch (op) {
      case 'i': {  // INST "module\nname\n"
        const std::string module = take_line("INST module");
        const std::string name = take_line("INST name");
        const Value* callee = resolve_global(module, name);
        fail("INST on " + callee->text + ": instantiating classes is not allowed in a checkpoint");
      }
      case 'o': {  // OBJ
        const std::vector<const Value*> items = pop_mark();
        if (items.empty()) fail("OBJ without a class");
        if (items[0]->kind != Kind::Global) fail(std::string("OBJ on a ") + kind_name(items[0]->kind));
        fail("OBJ on " + items[0]->text + ": instantiating classes is not allowed in a checkpoint");
      }
      case 0x81:    // NEWOBJ
      case 0x92: {  // NEWOBJ_EX
        const char* name = op == 0x81 ? "NEWOBJ" : "NEWOBJ_EX";
        if (op == 0x92) pop();
        pop();
        const Value* cls = pop();
        if (cls->kind != Kind::Global) fail(std::string(name) + " on a " + kind_name(cls->kind));
        fail(std::string(name) + " on " + cls->text + ": instantiating classes is not allowed in a checkpoint");
      }
      default:
        break;
    }
    static constexpr std::pair<uint8_t, const char*> kRefused[] = {
        {'P', "PERSID"},       {'I', "INT"},
        {'L', "LONG"},         {'F', "FLOAT"},
        {'S', "STRING"},       {'V', "UNICODE"},
        {'g', "GET"},          {'p', "PUT"},
        {0x82, "EXT1"},        {0x83, "EXT2"},
        {0x84, "EXT4"},        {0x96, "BYTEARRAY8"},
        {0x97, "NEXT_BUFFER"}, {0x98, "READONLY_BUFFER"},
    };
    for (const auto& [code, name] : kRefused) {
      if (code == op) fail(std::string("opcode ") + name + " is not allowed in a checkpoint");
    }
    fail("unknown opcode 0x" + std::string(1, "0123456789abcdef"[op >> 4]) + "0123456789abcdef"[op & 0xF]);
  }

  // None, True and False are shared: a pickle of a million Nones costs no values.
  static Value constant(Kind kind, bool boolean) {
    Value value;
    value.kind = kind;
    value.boolean = boolean;
    return value;
  }
  static inline const Value kNone = constant(Kind::None, false);
  static inline const Value kTrue = constant(Kind::Bool, true);
  static inline const Value kFalse = constant(Kind::Bool, false);

  Unpickler& owner_;
  std::span<const uint8_t> bytes_;
  size_t pos_;
  size_t start_;   // where this pickle began, for the budget
  size_t at_ = 0;  // offset of the opcode being executed
  std::vector<const Value*> stack_;
  size_t stack_high_ = 0;  // the most values the stack has held, as charged
  std::vector<size_t> marks_;
  size_t marks_high_ = 0;
  std::unordered_map<uint64_t, const Value*> memo_;
  std::unordered_map<const Value*, std::unordered_map<std::string, size_t>> dict_index_;
};

Unpickler::Unpickler(std::string name_for_errors, PidFormat pid_format)
    : name_(std::move(name_for_errors)), pid_format_(pid_format) {}

const Value& Unpickler::load(std::span<const uint8_t> bytes, size_t& pos) {
  Machine machine(*this, bytes, pos);
  return machine.run(pos);
}

}  // namespace vkdps::pickle
