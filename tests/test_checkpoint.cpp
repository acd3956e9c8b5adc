// Tests for the PyTorch checkpoint reader without Python: the restricted
// unpickler on hand-assembled pickles (what it accepts, every way it refuses
// code and malformed input), the legacy container with strided views, and
// the float64 -> float16 rounding the converter relies on. The Python
// converter as an oracle is in test_weights_file.cpp, crafted code-execution
// checkpoints through the CLI in test_cli.cpp; one through Weights::load here.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "vkdps/error.hpp"
#include "vkdps/vkdps.hpp"
#include "weights/half_float.hpp"
#include "weights/pickle_reader.hpp"
#include "weights/torch_checkpoint.hpp"

namespace vkdps {
namespace {

using pickle::Kind;
using pickle::Value;

// --- Assembling pickles ------------------------------------------------------

std::string le(uint64_t value, int bytes) {
  std::string out;
  for (int i = 0; i < bytes; ++i) out += static_cast<char>((value >> (8 * i)) & 0xFF);
  return out;
}

// An opcode byte and its operand.
std::string opcode(char op, const std::string& operand) {
  std::string out(1, op);
  out += operand;
  return out;
}
std::string unicode(const std::string& text) { return opcode('X', le(text.size(), 4) + text); }
std::string int32(int32_t value) { return opcode('J', le(static_cast<uint32_t>(value), 4)); }
std::string global(const std::string& module, const std::string& name) {
  return opcode('c', module + "\n" + name + "\n");
}
std::string call(const std::string& module, const std::string& name, const std::string& args) {
  return global(module, name) + "(" + args + "tR";
}
std::string pickled(const std::string& body, int protocol = 2) {
  return std::string("\x80") + static_cast<char>(protocol) + body + ".";
}

std::vector<uint8_t> bytes_of(const std::string& text) { return {text.begin(), text.end()}; }

// The unpickler as the legacy format uses it; each call gets a fresh arena.
struct Loaded {
  pickle::Unpickler unpickler{"test.pkl", pickle::PidFormat::Legacy};
  std::vector<uint8_t> bytes;
  const Value* value = nullptr;
};

std::unique_ptr<Loaded> load(const std::string& pickle_bytes) {
  auto loaded = std::make_unique<Loaded>();
  loaded->bytes = bytes_of(pickle_bytes);
  size_t pos = 0;
  loaded->value = &loaded->unpickler.load(loaded->bytes, pos);
  EXPECT_EQ(pos, loaded->bytes.size());
  return loaded;
}

std::string load_error(const std::string& pickle_bytes) {
  try {
    load(pickle_bytes);
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    return error.what();
  }
  return "";
}

// ('storage', torch.<type>, key, 'cpu', numel, None) as the legacy format writes it.
std::string storage_pid(const std::string& type, const std::string& key, int numel) {
  return opcode('(', unicode("storage") + global("torch", type) + unicode(key) + unicode("cpu") + int32(numel) + "NtQ");
}

std::string int_tuple(const std::vector<int>& values) {
  std::string out = "(";
  for (const int v : values) out += int32(v);
  return out + "t";
}

std::string tensor(const std::string& storage, int offset, const std::vector<int>& shape,
                   const std::vector<int>& strides) {
  return call("torch._utils", "_rebuild_tensor_v2",
              storage + int32(offset) + int_tuple(shape) + int_tuple(strides) + "\x89" +
                  call("collections", "OrderedDict", ""));
}

// A whole legacy checkpoint: the three header pickles, `object`, the key
// list, then each storage's element count and bytes.
std::vector<uint8_t> legacy_checkpoint(const std::string& object,
                                       const std::vector<std::pair<std::string, std::string>>& storages,
                                       const std::vector<uint64_t>& counts) {
  std::string out = pickled("\x8a\x0a" + std::string("\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19", 10));
  out += pickled("M" + le(1001, 2));
  out += pickled("}(" + unicode("little_endian") + "\x88u");
  out += pickled(object);
  std::string keys = "(";
  for (const auto& [key, data] : storages) keys += unicode(key);
  out += pickled(keys + "l");
  for (size_t i = 0; i < storages.size(); ++i) out += le(counts[i], 8) + storages[i].second;
  return bytes_of(out);
}

std::string doubles(const std::vector<double>& values) {
  std::string out(values.size() * 8, '\0');
  std::memcpy(out.data(), values.data(), out.size());
  return out;
}

std::string checkpoint_error(const std::vector<uint8_t>& bytes) {
  try {
    TorchCheckpoint checkpoint(bytes, "test.pth");
  } catch (const Error& error) {
    return error.what();
  }
  return "";
}

// --- The unpickler -----------------------------------------------------------

TEST(Unpickler, ReadsPlainValues) {
  const std::string body = std::string("}q\x00(", 4) + unicode("epoch") + "K\x09" + unicode("lr") + "G" +
                           std::string("\x3f\xb9\x99\x99\x99\x99\x99\x9a", 8) + unicode("big") + "\x8a\x09" +
                           std::string(8, '\0') + "\x01" + unicode("neg") + "\x8a\x01\xff" + unicode("list") +
                           std::string("](K\x01M\x00\x01J\xff\xff\xff\xff", 12) + "e" + unicode("tuple") +
                           "N\x88\x89\x87" + unicode("bytes") + "C\x02hi" + unicode("again") + std::string("h\x00u", 3);
  const auto loaded = load(pickled(body));
  const Value& dict = *loaded->value;
  ASSERT_EQ(dict.kind, Kind::Dict);
  EXPECT_EQ(dict.get("epoch")->integer, 9);
  EXPECT_EQ(dict.get("lr")->real, 0.1);
  EXPECT_EQ(dict.get("big")->kind, Kind::BigInt);
  EXPECT_EQ(dict.get("neg")->integer, -1);
  const Value* list = dict.get("list");
  ASSERT_EQ(list->items.size(), 3u);
  EXPECT_EQ(list->items[1]->integer, 256);
  EXPECT_EQ(list->items[2]->integer, -1);
  const Value* tuple = dict.get("tuple");
  ASSERT_EQ(tuple->items.size(), 3u);
  EXPECT_EQ(tuple->items[0]->kind, Kind::None);
  EXPECT_TRUE(tuple->items[1]->boolean);
  EXPECT_EQ(dict.get("bytes")->text, "hi");
  EXPECT_EQ(dict.get("again"), &dict);  // the memo hands out the same object, even inside itself
}

TEST(Unpickler, RepeatedKeyReplacesTheValueInPlace) {
  const auto loaded = load(pickled("}(" + unicode("a") + "K\x01" + unicode("b") + "K\x02" + unicode("a") + "K\x03u"));
  ASSERT_EQ(loaded->value->items.size(), 4u);
  EXPECT_EQ(loaded->value->items[0]->text, "a");
  EXPECT_EQ(loaded->value->get("a")->integer, 3);
}

TEST(Unpickler, RefusesGlobalsOutsideTheAllowListNamingThemAndTheOffset) {
  for (const auto& [module, name] :
       std::vector<std::pair<std::string, std::string>>{{"posix", "system"},
                                                        {"builtins", "eval"},
                                                        {"builtins", "exec"},
                                                        {"subprocess", "Popen"},
                                                        {"os", "system"},
                                                        {"torch", "load"},
                                                        {"torch.storage", "_load_from_bytes"},
                                                        {"collections", "defaultdict"},
                                                        {"collections", "OrderedDict "}}) {
    const std::string message = load_error(pickled("K\x01\x30" + call(module, name, unicode("touch x"))));
    EXPECT_NE(message.find("test.pkl: byte 5: the pickle references the global " + module + "." + name + ","),
              std::string::npos)
        << message;
  }
  // The same through STACK_GLOBAL and INST.
  EXPECT_NE(load_error(pickled("\x8c\x02os\x8c\x06system\x93(" + unicode("touch x") + "tR", 4))
                .find("byte 14: the pickle references the global os.system"),
            std::string::npos);
  EXPECT_NE(load_error(pickled("(" + unicode("touch x") + "ios\nsystem\n"))
                .find("byte 15: the pickle references the global os.system"),
            std::string::npos);
  // Deep inside an otherwise fine state dict.
  const std::string nested = "}(" + unicode("state_dict") + call("collections", "OrderedDict", "") + "(" +
                             unicode("w") + tensor(storage_pid("FloatStorage", "0", 4), 0, {4}, {1}) + unicode("x") +
                             call("posix", "system", unicode("touch x")) + "uu";
  EXPECT_NE(load_error(pickled(nested)).find("global posix.system"), std::string::npos);
}

TEST(Unpickler, RefusesCallsOnAnythingButAnAllowedCallable) {
  EXPECT_NE(load_error(pickled(unicode("posix.system") + "(" + unicode("touch x") + "tR"))
                .find("byte 33: REDUCE on a str, which is not an allowed callable"),
            std::string::npos);
  EXPECT_NE(load_error(pickled(call("torch", "FloatStorage", int32(3))))
                .find("REDUCE on torch.FloatStorage, which is not callable"),
            std::string::npos);
  EXPECT_NE(load_error(pickled("](K\x01"
                               "e}b"))
                .find("BUILD on a list"),
            std::string::npos);
  EXPECT_NE(load_error(pickled("(" + global("collections", "OrderedDict") + "o"))
                .find("OBJ on collections.OrderedDict: instantiating classes is not allowed"),
            std::string::npos);
  EXPECT_NE(
      load_error(pickled(global("collections", "OrderedDict") + ")\x81")).find("NEWOBJ on collections.OrderedDict"),
      std::string::npos);
  EXPECT_NE(load_error(pickled(call("collections", "OrderedDict", "K\x01"))).find("expected no arguments"),
            std::string::npos);
  EXPECT_NE(
      load_error(pickled(call("torch._utils", "_rebuild_tensor_v2", "K\x01K\x02"))).find("expected 6 or 7 arguments"),
      std::string::npos);
  EXPECT_NE(load_error(pickled(tensor(unicode("not a storage"), 0, {1}, {1}))).find("not a storage"),
            std::string::npos);
  // A state dict's OrderedDict may carry _metadata through BUILD.
  EXPECT_EQ(load_error(pickled(call("collections", "OrderedDict", "") + "}(" + unicode("_metadata") + "}ub")), "");
}

TEST(Unpickler, RefusesMalformedPicklesWithoutCrashing) {
  EXPECT_NE(load_error("K\x01.").find("byte 0: not a pickle of protocol 2 or later"), std::string::npos);
  EXPECT_NE(load_error("\x80\x01K\x01.").find("unsupported pickle protocol 1"), std::string::npos);
  EXPECT_NE(load_error(pickled("I1\n")).find("byte 2: opcode INT is not allowed"), std::string::npos);
  EXPECT_NE(load_error(pickled("\x82\x01")).find("opcode EXT1 is not allowed"), std::string::npos);
  EXPECT_NE(load_error(pickled("\xff")).find("unknown opcode 0xff"), std::string::npos);
  EXPECT_NE(load_error(pickled("h\x07")).find("memo entry 7 was never stored"), std::string::npos);
  EXPECT_NE(load_error(pickled("0")).find("stack underflow"), std::string::npos);
  EXPECT_NE(load_error(pickled("(K\x01\x86")).find("stack underflow"), std::string::npos);  // not below a MARK
  EXPECT_NE(load_error(pickled("K\x01K\x02")).find("STOP with 2 values left"), std::string::npos);
  EXPECT_NE(load_error(pickled("t")).find("no MARK"), std::string::npos);
  EXPECT_NE(load_error(pickled("K\x01s")).find("stack underflow"), std::string::npos);
  EXPECT_NE(load_error(pickled("K\x01K\x01K\x01s")).find("SETITEM on a int, not a dict"), std::string::npos);
  // Lengths far beyond the input are refused before anything is allocated.
  EXPECT_NE(load_error("\x80\x02X\xff\xff\xff\xff").find("truncated pickle (string)"), std::string::npos);
  EXPECT_NE(load_error("\x80\x02\x8e" + std::string(8, '\xff')).find("truncated pickle (bytes)"), std::string::npos);
  EXPECT_NE(load_error("\x80\x02\x8b\xff\xff\xff\x7f").find("truncated pickle (long)"), std::string::npos);
  // Every truncation of a real state dict is an error, never a crash.
  const std::string whole =
      pickled("}(" + unicode("w") + tensor(storage_pid("HalfStorage", "7", 4), 1, {3}, {1}) + "u");
  EXPECT_EQ(load_error(whole), "");
  for (size_t cut = 0; cut < whole.size(); ++cut) {
    EXPECT_NE(load_error(whole.substr(0, cut)), "") << "cut at " << cut;
  }
}

TEST(Unpickler, ChecksTensorViewsAgainstTheirStorage) {
  const auto loaded = load(pickled(tensor(storage_pid("DoubleStorage", "k", 10), 1, {2, 3}, {1, 2})));
  const Value& t = *loaded->value;
  ASSERT_EQ(t.kind, Kind::Tensor);
  EXPECT_EQ(t.tensor.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(t.tensor.strides, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(t.tensor.offset, 1u);
  EXPECT_EQ(t.tensor.storage->storage.type, pickle::StorageType::Double);
  EXPECT_EQ(loaded->unpickler.storages().at("k").root_numel, 10u);

  // Last element touched: 4 + 1 * 1 + 2 * 2 = 9 < 10 fits; offset 5 reaches 10.
  EXPECT_EQ(load_error(pickled(tensor(storage_pid("FloatStorage", "k", 10), 4, {2, 3}, {1, 2}))), "");
  EXPECT_NE(load_error(pickled(tensor(storage_pid("FloatStorage", "k", 10), 5, {2, 3}, {1, 2})))
                .find("reaches element 10 of a storage of 10 elements"),
            std::string::npos);
  EXPECT_NE(load_error(pickled(tensor(storage_pid("FloatStorage", "k", 10), 0, {2}, {-1}))).find("negative"),
            std::string::npos);
  EXPECT_NE(load_error(pickled(tensor(storage_pid("FloatStorage", "k", 10), 0, {2, 2}, {1}))).find("same length"),
            std::string::npos);
  EXPECT_NE(load_error(pickled("(" + storage_pid("FloatStorage", "k", 10) + storage_pid("HalfStorage", "k", 10) + "t"))
                .find("storage k is declared twice"),
            std::string::npos);
}

// --- The legacy container ----------------------------------------------------

TEST(TorchCheckpoint, LegacyViewsHonourStridesAndStorageOffsets) {
  // "a" and "b" are two views of one storage.
  const std::string object = "}(" + unicode("a") + tensor(storage_pid("DoubleStorage", "s", 7), 1, {2, 3}, {1, 2}) +
                             unicode("b") + tensor(storage_pid("DoubleStorage", "s", 7), 0, {2}, {3}) + unicode("c") +
                             tensor(storage_pid("HalfStorage", "h", 2), 0, {2}, {1}) + "u";
  const std::vector<uint8_t> bytes = legacy_checkpoint(
      object, {{"h", std::string("\x00\x3c\x00\xc0", 4)}, {"s", doubles({10, 11, 12, 13, 14, 15, 16})}}, {2, 7});
  const TorchCheckpoint checkpoint(bytes, "test.pth");
  const Value& root = checkpoint.root();
  std::vector<double> values{99, 99, 99, 99, 99, 99, 99, 99};  // replaced, not appended to
  checkpoint.values(root.get("a")->tensor, "a", values);
  EXPECT_EQ(values, (std::vector<double>{11, 13, 15, 12, 14, 16}));
  checkpoint.values(root.get("b")->tensor, "b", values);
  EXPECT_EQ(values, (std::vector<double>{10, 13}));
  checkpoint.values(root.get("c")->tensor, "c", values);
  EXPECT_EQ(values, (std::vector<double>{1.0, -2.0}));
}

TEST(TorchCheckpoint, LegacyStoragesMustMatchTheirDeclarations) {
  const std::string object = tensor(storage_pid("FloatStorage", "0", 2), 0, {2}, {1});
  const std::string data(8, '\0');
  EXPECT_EQ(checkpoint_error(legacy_checkpoint(object, {{"0", data}}, {2})), "");
  EXPECT_NE(checkpoint_error(legacy_checkpoint(object, {{"0", data}}, {3})).find("storage 0 holds 3 elements"),
            std::string::npos);
  EXPECT_NE(checkpoint_error(legacy_checkpoint(object, {{"0", data.substr(0, 7)}}, {2})).find("truncated"),
            std::string::npos);
  EXPECT_NE(
      checkpoint_error(legacy_checkpoint(object, {}, {})).find("storage 0 is used by a tensor but not in the file"),
      std::string::npos);
  EXPECT_NE(checkpoint_error(legacy_checkpoint(object, {{"0", data}, {"1", data}}, {2, 2}))
                .find("storage 1 is in the key list but no tensor uses it"),
            std::string::npos);
  // A storage that claims 2^40 elements in a tiny file: refused, nothing allocated.
  const std::string huge = tensor(storage_pid("FloatStorage", "0", 0), 0, {0}, {1});
  std::string big = huge;
  big.replace(big.find(int32(0) + "N"), 5, "\x8a\x06" + le(uint64_t{1} << 40, 6));
  EXPECT_NE(checkpoint_error(legacy_checkpoint(big, {{"0", data}}, {uint64_t{1} << 40})).find("truncated"),
            std::string::npos);
  // Not a torch.save file at all, or from a big-endian machine.
  EXPECT_NE(checkpoint_error(bytes_of(pickled("K\x01"))).find("without torch.save's magic number"), std::string::npos);
  std::vector<uint8_t> big_endian = legacy_checkpoint(object, {{"0", data}}, {2});
  const std::vector<uint8_t> little = bytes_of(unicode("little_endian") + "\x88");
  auto at = std::search(big_endian.begin(), big_endian.end(), little.begin(), little.end());
  ASSERT_NE(at, big_endian.end());
  at[static_cast<std::ptrdiff_t>(little.size()) - 1] = 0x89;
  EXPECT_NE(checkpoint_error(big_endian).find("big-endian checkpoints are not supported"), std::string::npos);
}

TEST(TorchCheckpoint, DetectsFormatsByContent) {
  EXPECT_TRUE(looks_like_torch_checkpoint(bytes_of("PK\x03\x04rest")));
  EXPECT_TRUE(looks_like_torch_checkpoint(bytes_of("\x80\x02\x8a\x0a")));
  EXPECT_FALSE(looks_like_torch_checkpoint(bytes_of("VKDPSWT")));
  EXPECT_FALSE(looks_like_torch_checkpoint(bytes_of("\x80\x01")));
  EXPECT_FALSE(looks_like_torch_checkpoint(bytes_of("")));
  EXPECT_NE(checkpoint_error(bytes_of("PK\x03\x04 not really a zip")).find("test.pth: not a readable zip archive"),
            std::string::npos);
  EXPECT_NE(checkpoint_error(bytes_of("VKDPSWT"))
                .find("test.pth: not a PyTorch checkpoint (neither a zip archive nor "
                      "a pickle of protocol 2 or later): it is already a vkdps weights "
                      "file"),
            std::string::npos);
  EXPECT_NE(checkpoint_error(bytes_of("\x80\x01K\x01.")).find("not a PyTorch checkpoint"), std::string::npos);
}

// --- Through the public API ---------------------------------------------------

TEST(WeightsLoad, RefusesACheckpointThatWouldRunCode) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("vkdps_crafted_" + std::to_string(::getpid()) + ".pth")).string();
  const std::string marker = path + ".ran";
  const std::vector<uint8_t> bytes = legacy_checkpoint(call("posix", "system", unicode("touch " + marker)), {}, {});
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  try {
    Weights::load(path);
    ADD_FAILURE() << "loaded";
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    EXPECT_NE(std::string(error.what()).find(path + ": byte "), std::string::npos) << error.what();
    EXPECT_NE(std::string(error.what()).find("the global posix.system"), std::string::npos) << error.what();
  }
  EXPECT_FALSE(std::filesystem::exists(marker));
  std::filesystem::remove(path);
}

// --- float64 -> float16 --------------------------------------------------------

TEST(HalfFloat, DoubleRoundsOnceToNearestEven) {
  EXPECT_EQ(double_to_half(1.0), 0x3C00);
  EXPECT_EQ(double_to_half(-2.0), 0xC000);
  EXPECT_EQ(double_to_half(65504.0), 0x7BFF);
  EXPECT_EQ(double_to_half(65519.99), 0x7BFF);
  EXPECT_EQ(double_to_half(65520.0), 0x7C00);            // the tie rounds to even: inf
  EXPECT_EQ(double_to_half(1.0 + 0x1p-11), 0x3C00);      // tie, to even
  EXPECT_EQ(double_to_half(1.0 + 3 * 0x1p-11), 0x3C02);  // tie, to even (up)
  // Just above a tie: float would round it onto the tie, then to even (0x3C00).
  EXPECT_EQ(double_to_half(1.0 + 0x1p-11 + 0x1p-40), 0x3C01);
  EXPECT_EQ(float_to_half(static_cast<float>(1.0 + 0x1p-11 + 0x1p-40)), 0x3C00);
  EXPECT_EQ(double_to_half(0x1p-24), 0x0001);  // smallest subnormal
  EXPECT_EQ(double_to_half(0x1p-25), 0x0000);  // tie between 0 and it: even
  EXPECT_EQ(double_to_half(0x1p-25 + 0x1p-60), 0x0001);
  EXPECT_EQ(double_to_half(0x1p-14 - 0x1p-30), 0x0400);  // rounds up into the normals
  EXPECT_EQ(double_to_half(-0.0), 0x8000);
  EXPECT_EQ(double_to_half(1e-300), 0x0000);
  EXPECT_EQ(double_to_half(INFINITY), 0x7C00);
  EXPECT_EQ(double_to_half(NAN) & 0x7C00, 0x7C00);
  EXPECT_NE(double_to_half(NAN) & 0x3FF, 0);
  // Agrees with the float path wherever the double is exactly a float.
  for (uint32_t bits = 0; bits < 0x80000000u; bits += 0x3F1Du) {
    const float value = std::bit_cast<float>(bits);
    if (std::isnan(value)) continue;
    ASSERT_EQ(double_to_half(value), float_to_half(value)) << value;
  }
}

}  // namespace
}  // namespace vkdps
