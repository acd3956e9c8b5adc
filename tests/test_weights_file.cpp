// Tests for the weights format (weights/FORMAT.md), its C++ reader/writer,
// the checkpoint converter (against weights/convert_checkpoint.py) and the
// .npy helpers.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <iterator>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "io/npy.hpp"
#include "net/dpsnet_weights.hpp"
#include "source_dir.hpp"
#include "vkdps/error.hpp"
#include "vkdps/vkdps.hpp"
#include "weights/bytes.hpp"
#include "weights/weights_file.hpp"

namespace vkdps {
namespace {

namespace fs = std::filesystem;

// --- Helpers ---------------------------------------------------------------

// Bitwise CRC-32 exactly as FORMAT.md writes it, independent of the reader's
// table-driven one.
uint32_t reference_crc32(const uint8_t* bytes, size_t size) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i) {
    crc ^= bytes[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

uint32_t get_u32(const std::vector<uint8_t>& bytes, size_t at) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= uint32_t{bytes[at + i]} << (8 * i);
  return v;
}

uint64_t get_u64(const std::vector<uint8_t>& bytes, size_t at) {
  return get_u32(bytes, at) | (uint64_t{get_u32(bytes, at + 4)} << 32);
}

void put_u32(std::vector<uint8_t>& bytes, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) bytes[at + i] = static_cast<uint8_t>(v >> (8 * i));
}

void put_u64(std::vector<uint8_t>& bytes, size_t at, uint64_t v) {
  for (int i = 0; i < 8; ++i) bytes[at + i] = static_cast<uint8_t>(v >> (8 * i));
}

// Recomputes the header checksum after a deliberate edit, so the edit reaches
// the check it is meant to trigger instead of the checksum check.
void reseal_header(std::vector<uint8_t>& bytes) {
  const size_t data_offset = static_cast<size_t>(get_u64(bytes, 56));
  std::vector<uint8_t> covered(bytes.begin(), bytes.begin() + 76);
  covered.insert(covered.end(), bytes.begin() + 80, bytes.begin() + data_offset);
  put_u32(bytes, 76, reference_crc32(covered.data(), covered.size()));
}

void reseal_data(std::vector<uint8_t>& bytes) {
  const size_t data_offset = static_cast<size_t>(get_u64(bytes, 56));
  put_u32(bytes, 72, reference_crc32(bytes.data() + data_offset, bytes.size() - data_offset));
  reseal_header(bytes);
}

// The message parse() throws, or "" if it accepts the bytes.
std::string parse_error(const std::vector<uint8_t>& bytes) {
  try {
    WeightsFile::parse(bytes, "crafted.vkdpsw");
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    return error.what();
  }
  return "";
}

std::string validate_error(const WeightsFile& file) {
  try {
    net::validate_dpsnet_weights(file, "model.vkdpsw");
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    return error.what();
  }
  return "";
}

// Two small tensors with a fixed layout (all offsets absolute):
//   table entry "a" at 80: name_length 80, name 82, dtype 83, rank 84,
//     dims 85 and 93, offset 101, byte_size 109;
//   table entry "b" at 117: name_length 117, name 119, dtype 120, rank 121,
//     dim 122, offset 130, byte_size 138; table ends at 146;
//   data_offset 192: "a" at data offset 0 (24 bytes), "b" at 64 (16 bytes);
//   data_size 128, file size 320.
constexpr size_t kNameA = 82, kRankA = 84, kDimA0 = 85, kOffsetA = 101, kSizeA = 109;
constexpr size_t kNameLengthB = 117, kNameB = 119, kDTypeB = 120, kOffsetB = 130;
constexpr size_t kTableEnd = 146, kDataOffset = 192, kFileSize = 320;

std::vector<WeightTensor> small_tensors() {
  return {{"a", {2, 3}, {1, -2, 3.5f, 0.25f, -0.0f, 1e-20f}}, {"b", {4}, {7, 8, 9, 10}}};
}

std::vector<uint8_t> small_file() { return WeightsFile::serialize({}, small_tensors(), false); }

std::vector<WeightTensor> random_dpsnet_tensors(unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0f, 0.1f);
  std::vector<WeightTensor> tensors;
  for (const auto& [name, shape] : net::dpsnet_weight_schema()) {
    size_t count = 1;
    for (const int64_t dim : shape) count *= static_cast<size_t>(dim);
    WeightTensor tensor{name, shape, std::vector<float>(count)};
    for (float& v : tensor.values) v = normal(rng);
    tensors.push_back(std::move(tensor));
  }
  return tensors;
}

WeightsFile parse_tensors(const std::vector<WeightTensor>& tensors, bool fp16 = false) {
  return WeightsFile::parse(WeightsFile::serialize({}, tensors, fp16), "model.vkdpsw");
}

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() / ("vkdps_test_" + std::to_string(std::random_device{}()));
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

// --- Round trips -----------------------------------------------------------

TEST(WeightsFile, RoundTripF32IsExact) {
  const WeightsHeader header{"dpsnet", 32};
  const auto tensors = small_tensors();
  const std::vector<uint8_t> bytes = WeightsFile::serialize(header, tensors, false);
  const WeightsFile file = WeightsFile::parse(bytes, "x");
  EXPECT_EQ(file.header().architecture, "dpsnet");
  EXPECT_EQ(file.header().feature_channels, 32);
  // The format's default label count and minimum depth (bytes 32 and 36) hold the one set of defaults.
  EXPECT_EQ(bytes::read_u32(bytes.data() + 32), static_cast<uint32_t>(kDefaultLabels));
  EXPECT_EQ(std::bit_cast<float>(bytes::read_u32(bytes.data() + 36)), kDefaultMinDepth);
  ASSERT_EQ(file.tensors().size(), 2u);
  for (size_t i = 0; i < tensors.size(); ++i) {
    EXPECT_EQ(file.tensors()[i].name, tensors[i].name);  // table order is kept
    EXPECT_EQ(file.tensors()[i].shape, tensors[i].shape);
    ASSERT_EQ(file.tensors()[i].values.size(), tensors[i].values.size());
    for (size_t k = 0; k < tensors[i].values.size(); ++k) {
      EXPECT_EQ(std::bit_cast<uint32_t>(file.tensors()[i].values[k]), std::bit_cast<uint32_t>(tensors[i].values[k]));
    }
  }
  EXPECT_TRUE(file.has("a"));
  EXPECT_FALSE(file.has("c"));
  EXPECT_EQ(file.tensor("b").values[3], 10.0f);
}

TEST(WeightsFile, RoundTripF16RoundsToNearestEven) {
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<float> input = {1.0f,     1.0f / 3, 65504.0f,   65519.0f, 65520.0f, -0.0f, 1e-7f,
                                    0x1p-24f, 0x1p-25f, 0x1.8p-25f, 0x1p-14f, -2.5e-5f, 1e9f,  1.0f + 0x1p-11f};
  const std::vector<float> expected = {1.0f, 0.333251953125f, 65504.0f, 65504.0f,    inf, -0.0f, 0x2p-24f, 0x1p-24f,
                                       0.0f, 0x1p-24f,        0x1p-14f, -0x1a3p-24f, inf, 1.0f};
  const WeightsFile file = parse_tensors({{"t", {static_cast<int64_t>(input.size())}, input}}, true);
  const auto& values = file.tensor("t").values;
  ASSERT_EQ(values.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(values[i], expected[i]) << "input " << input[i];
    EXPECT_EQ(std::signbit(values[i]), std::signbit(expected[i])) << "input " << input[i];
  }
  // NaN survives as NaN.
  const WeightsFile nan_file = parse_tensors({{"n", {1}, {std::numeric_limits<float>::quiet_NaN()}}}, true);
  EXPECT_TRUE(std::isnan(nan_file.tensor("n").values[0]));
}

TEST(WeightsFile, RandomF16IsWithinHalfAnUlp) {
  const auto tensors = random_dpsnet_tensors(3);
  const WeightsFile file = parse_tensors(tensors, true);
  for (size_t t = 0; t < tensors.size(); ++t) {
    const auto& original = tensors[t].values;
    const auto& decoded = file.tensors()[t].values;
    for (size_t i = 0; i < original.size(); ++i) {
      // binary16 keeps 11 significant bits; subnormals have a fixed 2^-25 half-step.
      ASSERT_LE(std::abs(decoded[i] - original[i]), std::abs(original[i]) * 0x1p-11f + 0x1p-25f)
          << tensors[t].name << "[" << i << "]";
    }
  }
}

TEST(WeightsFile, SaveAndLoadThroughTheFileSystem) {
  TempDir dir;
  const std::string path = dir.file("model.vkdpsw");
  WeightsFile::save(path, {}, small_tensors(), false);
  WeightsFile::save(path, {}, small_tensors(), true);  // replaces the first one
  const WeightsFile file = WeightsFile::load(path);
  EXPECT_EQ(file.tensor("a").values[2], 3.5f);
  EXPECT_EQ(file.tensor("a").values[5], 0.0f) << "1e-20 underflows only in the fp16 file";
  size_t entries = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(fs::path(path).parent_path())) {
    ++entries;
  }
  EXPECT_EQ(entries, 1u) << "the temporary file must be renamed away";

  try {
    WeightsFile::save(dir.file("no/such/dir.vkdpsw"), {}, small_tensors(), false);
    FAIL() << "saving into a missing directory must throw";
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::Io);
    EXPECT_EQ(std::string(error.what()).rfind(dir.file("no/such/dir.vkdpsw") + ": cannot create", 0), 0u)
        << error.what();
  }
}

TEST(WeightsFile, LayoutMatchesFormatDocument) {
  const std::vector<uint8_t> bytes = small_file();
  ASSERT_EQ(bytes.size(), kFileSize);
  EXPECT_EQ(std::memcmp(bytes.data(), "VKDPSWT\0", 8), 0);
  EXPECT_EQ(get_u32(bytes, 8), 1u);   // version
  EXPECT_EQ(get_u32(bytes, 12), 1u);  // BN folded
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(&bytes[16])), "dpsnet");
  EXPECT_EQ(get_u32(bytes, 32), 64u);
  EXPECT_EQ(std::bit_cast<float>(get_u32(bytes, 36)), 0.5f);
  EXPECT_EQ(get_u32(bytes, 40), 32u);
  EXPECT_EQ(get_u32(bytes, 44), 2u);
  EXPECT_EQ(get_u64(bytes, 48), kTableEnd - 80);  // table_size
  EXPECT_EQ(get_u64(bytes, 56), kDataOffset);
  EXPECT_EQ(get_u64(bytes, 64), kFileSize - kDataOffset);
  EXPECT_EQ(bytes[kNameA], 'a');
  EXPECT_EQ(bytes[kRankA], 2);
  EXPECT_EQ(get_u64(bytes, kDimA0), 2u);
  EXPECT_EQ(get_u64(bytes, kOffsetA), 0u);
  EXPECT_EQ(get_u64(bytes, kSizeA), 24u);
  EXPECT_EQ(bytes[kNameB], 'b');
  EXPECT_EQ(get_u64(bytes, kOffsetB), 64u);
  EXPECT_EQ(std::bit_cast<float>(get_u32(bytes, kDataOffset + 64)), 7.0f);
  const char check[] = "123456789";
  EXPECT_EQ(reference_crc32(reinterpret_cast<const uint8_t*>(check), 9), 0xCBF43926u);
  std::vector<uint8_t> resealed = bytes;
  reseal_data(resealed);
  EXPECT_EQ(resealed, bytes) << "stored checksums differ from FORMAT.md's CRC-32";
}

// --- DPSNet schema ---------------------------------------------------------

TEST(DpsnetSchema, HasEveryConvolutionAndFoldedBias) {
  const auto schema = net::dpsnet_weight_schema();
  // 80 convolutions, 71 of them followed by a BatchNorm and so given a bias.
  ASSERT_EQ(schema.size(), 151u);
  std::set<std::string> names;
  size_t weight_values = 0;
  size_t bias_values = 0;
  size_t biases = 0;
  for (const auto& [name, shape] : schema) {
    EXPECT_TRUE(names.insert(name).second) << name << " listed twice";
    size_t count = 1;
    for (const int64_t dim : shape) count *= static_cast<size_t>(dim);
    if (name.ends_with(".bias")) {
      ++biases;
      bias_values += count;
    } else {
      weight_values += count;
    }
  }
  EXPECT_EQ(biases, 71u);
  // The checkpoint learns conv weights plus gamma and beta per BatchNorm
  // channel; folding leaves one bias per channel.
  EXPECT_EQ(weight_values + 2 * bias_values, 4190432u);
  EXPECT_EQ(weight_values + bias_values, 4185760u);

  const std::map<std::string, std::vector<int64_t>> spot_checks = {
      {"feature_extraction.firstconv.0.0.weight", {32, 3, 3, 3}},
      {"feature_extraction.firstconv.0.0.bias", {32}},
      {"feature_extraction.layer1.0.conv1.0.0.weight", {32, 32, 3, 3}},
      {"feature_extraction.layer1.0.conv2.0.bias", {32}},
      {"feature_extraction.layer2.0.conv1.0.0.weight", {64, 32, 3, 3}},
      {"feature_extraction.layer2.0.downsample.0.weight", {64, 32, 1, 1}},
      {"feature_extraction.layer2.15.conv2.0.weight", {64, 64, 3, 3}},
      {"feature_extraction.layer3.0.downsample.0.weight", {128, 64, 1, 1}},
      {"feature_extraction.layer4.2.conv2.0.bias", {128}},
      {"feature_extraction.branch1.1.0.weight", {32, 128, 1, 1}},
      {"feature_extraction.branch4.1.0.bias", {32}},
      {"feature_extraction.lastconv.0.0.weight", {128, 320, 3, 3}},
      {"feature_extraction.lastconv.2.weight", {32, 128, 1, 1}},
      {"convs.0.0.weight", {128, 33, 3, 3}},
      {"convs.3.0.weight", {96, 128, 3, 3}},
      {"convs.6.0.weight", {1, 32, 3, 3}},
      {"dres0.0.0.weight", {32, 64, 3, 3, 3}},
      {"dres0.2.0.bias", {32}},
      {"dres4.2.0.weight", {32, 32, 3, 3, 3}},
      {"classify.0.0.bias", {32}},
      {"classify.2.weight", {1, 32, 3, 3, 3}},
  };
  const std::map<std::string, std::vector<int64_t>> by_name(schema.begin(), schema.end());
  for (const auto& [name, shape] : spot_checks) {
    ASSERT_TRUE(by_name.count(name)) << name;
    EXPECT_EQ(by_name.at(name), shape) << name;
  }
  for (const char* no_bias :
       {"feature_extraction.lastconv.2.bias", "convs.0.0.bias", "convs.6.0.bias", "classify.2.bias",
        "feature_extraction.layer4.0.downsample.0.weight", "feature_extraction.layer1.0.downsample.0.weight"}) {
    EXPECT_FALSE(by_name.count(no_bias)) << no_bias;
  }
}

TEST(DpsnetSchema, FullRandomFileValidates) {
  const auto tensors = random_dpsnet_tensors(1);
  EXPECT_EQ(validate_error(parse_tensors(tensors, false)), "");
  EXPECT_EQ(validate_error(parse_tensors(tensors, true)), "");
}

TEST(DpsnetSchema, RejectsMissingTensor) {
  auto tensors = random_dpsnet_tensors(2);
  std::erase_if(tensors, [](const WeightTensor& t) { return t.name == "feature_extraction.layer1.0.conv1.0.0.bias"; });
  const std::string message = validate_error(parse_tensors(tensors));
  EXPECT_NE(message.find("model.vkdpsw: not DPSNet weights"), std::string::npos) << message;
  EXPECT_NE(message.find("missing 1 tensor (first: feature_extraction.layer1.0.conv1.0.0.bias)"), std::string::npos)
      << message;
}

TEST(DpsnetSchema, RejectsExtraTensor) {
  auto tensors = random_dpsnet_tensors(2);
  tensors.push_back({"dres5.0.0.weight", {1}, {0.0f}});
  const std::string message = validate_error(parse_tensors(tensors));
  EXPECT_NE(message.find("1 unexpected tensor (first: dres5.0.0.weight)"), std::string::npos) << message;
}

TEST(DpsnetSchema, RejectsMisshapenTensor) {
  auto tensors = random_dpsnet_tensors(2);
  for (auto& tensor : tensors) {
    if (tensor.name == "convs.6.0.weight") tensor.shape = {32, 1, 3, 3};
  }
  const std::string message = validate_error(parse_tensors(tensors));
  EXPECT_NE(message.find("1 misshapen tensor (first: convs.6.0.weight is [32, 1, 3, 3], "
                         "expected [1, 32, 3, 3])"),
            std::string::npos)
      << message;
}

TEST(DpsnetSchema, ReportsCountsAndFirstFewOfEachProblem) {
  auto tensors = random_dpsnet_tensors(2);
  tensors.erase(tensors.begin(), tensors.begin() + 10);
  tensors.push_back({"x", {1}, {0.0f}});
  const std::string message = validate_error(parse_tensors(tensors));
  EXPECT_NE(message.find("missing 10 tensors (first: feature_extraction.firstconv.0.0.weight, "
                         "feature_extraction.firstconv.0.0.bias, "
                         "feature_extraction.firstconv.2.0.weight, ...)"),
            std::string::npos)
      << message;
  EXPECT_NE(message.find("; 1 unexpected tensor (first: x)"), std::string::npos) << message;
}

TEST(DpsnetSchema, RejectsNonFiniteValue) {
  auto tensors = random_dpsnet_tensors(2);
  tensors[20].values[17] = std::numeric_limits<float>::quiet_NaN();
  const std::string message = validate_error(parse_tensors(tensors));
  EXPECT_NE(message.find("tensor '" + tensors[20].name + "' has a non-finite value"), std::string::npos) << message;
  EXPECT_NE(message.find("at index 17"), std::string::npos) << message;

  // An fp16 overflow is caught the same way.
  tensors[20].values[17] = 1e6f;
  EXPECT_NE(validate_error(parse_tensors(tensors, true)).find("at index 17"), std::string::npos);
}

TEST(DpsnetSchema, RejectsOtherArchitecture) {
  WeightsHeader header;
  header.architecture = "psmnet";
  const auto bytes = WeightsFile::serialize(header, random_dpsnet_tensors(2), false);
  EXPECT_NE(validate_error(WeightsFile::parse(bytes, "m")).find("architecture is 'psmnet'"), std::string::npos);
}

// --- Rejections by the parser ----------------------------------------------

TEST(WeightsFileParse, AcceptsTheUntamperedFile) { EXPECT_EQ(parse_error(small_file()), ""); }

TEST(WeightsFileParse, RejectsWrongMagic) {
  auto bytes = small_file();
  bytes[3] = 'X';
  const std::string message = parse_error(bytes);
  EXPECT_EQ(message.rfind("crafted.vkdpsw: not a vkdps weights file (wrong magic)", 0), 0u) << message;
}

TEST(WeightsFileParse, RejectsUnsupportedVersion) {
  auto bytes = small_file();
  put_u32(bytes, 8, 2);
  EXPECT_NE(parse_error(bytes).find("unsupported format version 2"), std::string::npos);
}

TEST(WeightsFileParse, RejectsTruncationAnywhere) {
  const auto bytes = small_file();
  for (const size_t size : {size_t{0}, size_t{8}, size_t{79}, size_t{80}, size_t{100}, kTableEnd, kDataOffset,
                            kDataOffset + 30, kFileSize - 1}) {
    const std::vector<uint8_t> cut(bytes.begin(), bytes.begin() + size);
    const std::string message = parse_error(cut);
    EXPECT_NE(message.find("crafted.vkdpsw: truncated"), std::string::npos) << "at " << size << ": " << message;
  }
}

TEST(WeightsFileParse, RejectsTrailingBytes) {
  auto bytes = small_file();
  bytes.push_back(0);
  EXPECT_NE(parse_error(bytes).find("1 unexpected bytes after the data region"), std::string::npos);
}

TEST(WeightsFileParse, RejectsCorruptTableByHeaderChecksum) {
  auto bytes = small_file();
  bytes[kOffsetB] ^= 0x40;  // a flipped bit in a tensor offset
  const std::string message = parse_error(bytes);
  EXPECT_NE(message.find("header checksum mismatch"), std::string::npos) << message;
  bytes = small_file();
  bytes[33] ^= 1;  // default label count
  EXPECT_NE(parse_error(bytes).find("header checksum mismatch"), std::string::npos);
}

TEST(WeightsFileParse, RejectsCorruptData) {
  auto bytes = small_file();
  bytes[kDataOffset + 65] ^= 0x01;
  const std::string message = parse_error(bytes);
  EXPECT_NE(message.find("data checksum mismatch"), std::string::npos) << message;
  bytes = small_file();
  bytes[kFileSize - 1] ^= 0x01;  // padding is covered too
  EXPECT_NE(parse_error(bytes).find("data checksum mismatch"), std::string::npos);
}

TEST(WeightsFileParse, RejectsOffsetOutOfBounds) {
  auto bytes = small_file();
  put_u64(bytes, kOffsetB, 128);  // 16 bytes at 128 in a 128-byte region
  reseal_header(bytes);
  std::string message = parse_error(bytes);
  EXPECT_NE(message.find("tensor 'b': 16 bytes at data offset 128 lie outside the 128-byte data region"),
            std::string::npos)
      << message;
  put_u64(bytes, kOffsetB, ~uint64_t{63});  // offset + size would wrap around
  reseal_header(bytes);
  message = parse_error(bytes);
  EXPECT_NE(message.find("lie outside"), std::string::npos) << message;
}

TEST(WeightsFileParse, RejectsMisalignedOffset) {
  auto bytes = small_file();
  put_u64(bytes, kOffsetB, 32);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensor 'b': data offset 32 is not a multiple of 64"), std::string::npos);
}

TEST(WeightsFileParse, RejectsOverlappingTensors) {
  auto bytes = small_file();
  put_u64(bytes, kOffsetB, 0);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensors 'a' and 'b' overlap"), std::string::npos);
}

TEST(WeightsFileParse, RejectsSizeNotMatchingShape) {
  auto bytes = small_file();
  put_u64(bytes, kSizeA, 28);
  reseal_header(bytes);
  const std::string message = parse_error(bytes);
  EXPECT_NE(message.find("tensor 'a': byte size 28 does not match shape [2, 3] of f32"), std::string::npos) << message;
}

TEST(WeightsFileParse, RejectsAbsurdShapes) {
  auto bytes = small_file();
  bytes[kRankA] = 9;
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensor 'a': rank 9 is not in 1..8"), std::string::npos);

  bytes = small_file();
  put_u64(bytes, kDimA0, 0);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("dimension 0 is 0"), std::string::npos);

  bytes = small_file();
  put_u64(bytes, kDimA0, uint64_t{1} << 40);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("dimension 0 is 1099511627776"), std::string::npos);
}

TEST(WeightsFileParse, RejectsElementCountOverflow) {
  // Eight dimensions of 2^31 - 1 multiply past 2^64.
  const std::vector<WeightTensor> tensors = {{"big", {1, 1, 1, 1, 1, 1, 1, 1}, {1.0f}}};
  auto bytes = WeightsFile::serialize({}, tensors, false);
  constexpr size_t kDims = 80 + 2 + 3 + 2;
  for (size_t d = 0; d < 8; ++d) put_u64(bytes, kDims + 8 * d, (uint64_t{1} << 31) - 1);
  reseal_header(bytes);
  const std::string message = parse_error(bytes);
  EXPECT_NE(message.find("tensor 'big': shape"), std::string::npos) << message;
  EXPECT_NE(message.find("overflows the element count"), std::string::npos) << message;
}

TEST(WeightsFileParse, RejectsBadNames) {
  auto bytes = small_file();
  bytes[kNameB] = 0xFF;
  reseal_header(bytes);
  std::string message = parse_error(bytes);
  EXPECT_NE(message.find("tensor table entry 1: name \"\\xff\" is not valid UTF-8"), std::string::npos) << message;

  bytes = small_file();
  bytes[kNameB] = 'a';
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("duplicate tensor name 'a'"), std::string::npos);

  bytes = small_file();
  bytes[kNameLengthB] = 0x2C;  // 300 bytes
  bytes[kNameLengthB + 1] = 0x01;
  reseal_header(bytes);
  message = parse_error(bytes);
  EXPECT_NE(message.find("tensor table entry 1: name length 300 is not in 1..256"), std::string::npos) << message;

  bytes = small_file();
  bytes[kNameLengthB] = 40;  // runs past the end of the table
  reseal_header(bytes);
  message = parse_error(bytes);
  EXPECT_NE(message.find("tensor table entry 1 is truncated"), std::string::npos) << message;
}

TEST(WeightsFileParse, RejectsBadTableFraming) {
  auto bytes = small_file();
  put_u64(bytes, 48, kTableEnd - 80 + 4);  // table_size claims 4 bytes of the padding
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensor table has 4 unused bytes"), std::string::npos);

  bytes = small_file();
  put_u32(bytes, 44, 3);  // one entry more than there is
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensor table entry 2 is truncated"), std::string::npos);

  bytes = small_file();
  put_u64(bytes, 56, kDataOffset + 8);
  EXPECT_NE(parse_error(bytes).find("data offset 200 is not a multiple of 64"), std::string::npos);
}

TEST(WeightsFileParse, RejectsBadHeaderFields) {
  auto bytes = small_file();
  put_u32(bytes, 12, 0);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("BatchNorm is not folded"), std::string::npos);

  bytes = small_file();
  put_u32(bytes, 12, 3);
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("unknown header flags 0x00000002"), std::string::npos);

  bytes = small_file();
  bytes[kDTypeB] = 7;
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("tensor 'b': unknown dtype code 7"), std::string::npos);

  bytes = small_file();
  std::fill(bytes.begin() + 16, bytes.begin() + 32, 'x');  // no NUL terminator
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("architecture field"), std::string::npos);

  bytes = small_file();
  put_u32(bytes, 36, std::bit_cast<uint32_t>(-1.0f));
  reseal_header(bytes);
  EXPECT_NE(parse_error(bytes).find("default minimum depth"), std::string::npos);
}

TEST(WeightsFile, LoadNamesThePath) {
  TempDir dir;
  const std::string missing = dir.file("absent.vkdpsw");
  try {
    WeightsFile::load(missing);
    FAIL() << "loading a missing file must throw";
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    EXPECT_EQ(std::string(error.what()).rfind(missing + ": cannot open", 0), 0u) << error.what();
  }
  const std::string cut = dir.file("cut.vkdpsw");
  const auto bytes = small_file();
  std::ofstream(cut, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), 150);
  try {
    WeightsFile::load(cut);
    FAIL() << "loading a truncated file must throw";
  } catch (const Error& error) {
    EXPECT_EQ(std::string(error.what()).rfind(cut + ": truncated", 0), 0u) << error.what();
  }
}

TEST(WeightsFile, TensorLookupNamesMissingTensor) {
  const WeightsFile file = WeightsFile::parse(small_file(), "x");
  try {
    file.tensor("classify.2.weight");
    FAIL() << "looking up a missing tensor must throw";
  } catch (const Error& error) {
    EXPECT_NE(std::string(error.what()).find("classify.2.weight"), std::string::npos);
  }
}

TEST(WeightsFile, NamesAreUtf8) {
  const std::string name =
      "gr\xC3\xBC\xC3\x9F"
      "e.\xE2\x82\xAC.\xF0\x9F\x98\x80";  // "grüße.€.😀"
  EXPECT_EQ(parse_tensors({{name, {1}, {1.0f}}}).tensors()[0].name, name);
}

TEST(WeightsFile, SerializeRejectsWhatTheFormatCannotHold) {
  const auto expect_invalid = [](const std::vector<WeightTensor>& tensors, const char* needle) {
    try {
      WeightsFile::serialize({}, tensors, false);
      ADD_FAILURE() << "expected rejection mentioning " << needle;
    } catch (const Error& error) {
      EXPECT_EQ(error.code(), ErrorCode::InvalidArgument);
      EXPECT_NE(std::string(error.what()).find(needle), std::string::npos) << error.what();
    }
  };
  expect_invalid({{"a", {2}, {1.0f}}}, "needs 2 values, got 1");
  expect_invalid({{"a", {1}, {1.0f}}, {"a", {1}, {1.0f}}}, "appears twice");
  expect_invalid({{"", {1}, {1.0f}}}, "name must be");
  expect_invalid({{"\xC0\xAF", {1}, {1.0f}}}, "name must be");      // overlong '/'
  expect_invalid({{"\xED\xA0\x80", {1}, {1.0f}}}, "name must be");  // UTF-16 surrogate
  expect_invalid({{"a\tb", {1}, {1.0f}}}, "name must be");
  expect_invalid({{std::string(257, 'n'), {1}, {1.0f}}}, "name must be");
  expect_invalid({{"a", {}, {1.0f}}}, "rank");
  expect_invalid({{"a", {-1}, {}}}, "dimension out of range");
}

// --- .npy --------------------------------------------------------------------

std::vector<uint8_t> npy_bytes(const std::string& header, const std::vector<uint8_t>& data, uint8_t major = 1) {
  std::vector<uint8_t> bytes = {0x93, 'N', 'U', 'M', 'P', 'Y', major, 0};
  bytes.push_back(static_cast<uint8_t>(header.size()));
  bytes.push_back(static_cast<uint8_t>(header.size() >> 8));
  if (major == 2) bytes.insert(bytes.end(), {0, 0});
  bytes.insert(bytes.end(), header.begin(), header.end());
  bytes.insert(bytes.end(), data.begin(), data.end());
  return bytes;
}

void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

std::string npy_error(const std::string& path) {
  try {
    read_npy(path);
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::InvalidInput);
    return error.what();
  }
  return "";
}

TEST(Npy, RoundTripF32) {
  TempDir dir;
  for (const std::vector<size_t>& shape :
       {std::vector<size_t>{2, 3}, std::vector<size_t>{5}, std::vector<size_t>{}, std::vector<size_t>{0, 4}}) {
    size_t count = 1;
    for (const size_t dim : shape) count *= dim;
    std::vector<float> values(count);
    for (size_t i = 0; i < count; ++i) values[i] = 0.5f * static_cast<float>(i) - 1.0f;
    const std::string path = dir.file("a.npy");
    write_npy_f32(path, shape, values.data());
    const NpyArray array = read_npy(path);
    EXPECT_EQ(array.dtype, "<f4");
    EXPECT_EQ(array.shape, shape);
    EXPECT_EQ(npy_as_float(array), values);
    EXPECT_EQ((fs::file_size(path) - count * 4) % 64, 0u) << "data must start 64-byte aligned";
  }
}

TEST(Npy, ReadsOtherDtypesAndVersion2) {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  write_bytes(path, npy_bytes("{'descr': '|u1', 'fortran_order': False, 'shape': (3,), }\n", {0, 7, 255}));
  EXPECT_EQ(npy_as_float(read_npy(path)), (std::vector<float>{0, 7, 255}));
  write_bytes(path, npy_bytes("{'shape': (2,), 'fortran_order': False, 'descr': '<u2'}\n", {0x01, 0x02, 0xFF, 0xFF}));
  EXPECT_EQ(npy_as_double(read_npy(path)), (std::vector<double>{513, 65535}));
  const double value = 0.1;
  std::vector<uint8_t> data(8);
  std::memcpy(data.data(), &value, 8);  // the test host is little-endian like the file
  write_bytes(path, npy_bytes("{\"descr\": \"<f8\", \"fortran_order\": False, \"shape\": ()}", data, 2));
  EXPECT_EQ(npy_as_double(read_npy(path)), (std::vector<double>{0.1}));
  EXPECT_EQ(npy_as_float(read_npy(path)), (std::vector<float>{0.1f}));
}

TEST(Npy, RejectsBadFiles) {
  TempDir dir;
  const std::string path = dir.file("bad.npy");
  const std::string good = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }\n";
  const std::vector<uint8_t> eight(8, 0);

  auto bytes = npy_bytes(good, eight);
  bytes[1] = 'X';
  write_bytes(path, bytes);
  EXPECT_EQ(npy_error(path), path + ": not a .npy file (wrong magic)");

  write_bytes(path, npy_bytes(good, eight, 3));
  EXPECT_NE(npy_error(path).find("unsupported .npy format version 3.0"), std::string::npos);

  write_bytes(path, npy_bytes("{'descr': '<f4', 'fortran_order': True, 'shape': (2,), }", eight));
  EXPECT_NE(npy_error(path).find(path + ": Fortran-order arrays are not supported"), std::string::npos);

  write_bytes(path, npy_bytes("{'descr': '>f4', 'fortran_order': False, 'shape': (2,), }", eight));
  EXPECT_NE(npy_error(path).find("unsupported dtype '>f4'"), std::string::npos);

  write_bytes(path, npy_bytes(good, std::vector<uint8_t>(6)));
  EXPECT_NE(npy_error(path).find(path + ": truncated: shape (2,) of <f4 needs 8 data bytes, the "
                                        "file has 6"),
            std::string::npos);

  write_bytes(path, npy_bytes(good, std::vector<uint8_t>(12)));
  EXPECT_NE(npy_error(path).find("4 unexpected bytes"), std::string::npos);

  for (const char* header :
       {"{'descr': '<f4', 'fortran_order': False}", "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (-2,)}",
        "{'descr': '<f4' 'fortran_order': False, 'shape': (2,)}",
        "{'descr': '<f4', 'fortran_order': Maybe, 'shape': (2,)}"}) {
    write_bytes(path, npy_bytes(header, eight));
    EXPECT_NE(npy_error(path).find(path + ": malformed .npy header"), std::string::npos) << header;
  }

  bytes = npy_bytes(good, eight);
  bytes.resize(20);  // cut inside the header
  write_bytes(path, bytes);
  EXPECT_NE(npy_error(path).find("truncated .npy header"), std::string::npos);

  EXPECT_NE(npy_error(dir.file("absent.npy")).find("cannot open"), std::string::npos);

  const float value = 1.0f;
  try {
    write_npy_f32(dir.file("no/such/dir.npy"), {1}, &value);
    FAIL() << "writing into a missing directory must throw";
  } catch (const Error& error) {
    EXPECT_EQ(error.code(), ErrorCode::Io);
  }
}

// --- The checkpoint converter, with the Python one as its oracle -------------

bool python_has_torch() { return std::system("/usr/bin/python3 -c 'import torch, numpy' >/dev/null 2>&1") == 0; }

struct CommandResult {
  int exit_code;
  std::string output;  // stdout and stderr together
};

CommandResult run_command(const std::string& command) {
  CommandResult result{-1, ""};
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return result;
  char buffer[4096];
  size_t read = 0;
  while ((read = fread(buffer, 1, sizeof buffer, pipe)) > 0) result.output.append(buffer, read);
  const int status = pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

std::string quoted(const std::string& text) { return "'" + text + "'"; }

// The BatchNorm of a folded convolution "X.weight" is "B" where X ends in
// ".0" and B is X with that last "0" replaced by "1" (weights/FORMAT.md).
std::string batchnorm_key(const std::string& weight_name) {
  const std::string conv = weight_name.substr(0, weight_name.size() - std::string(".weight").size());
  return conv.substr(0, conv.size() - 1) + "1";
}

std::vector<double> raw(const std::string& dir, const std::string& key) {
  return npy_as_double(read_npy(dir + "/raw/" + key + ".npy"));
}

// Folds the raw checkpoint entries in double, independently of the converter,
// and compares with what `file` holds.
void expect_folded(const WeightsFile& file, const std::string& dir, double relative_tolerance) {
  const auto schema = net::dpsnet_weight_schema();
  std::set<std::string> with_bias;
  for (const auto& [name, shape] : schema) {
    if (name.ends_with(".bias")) with_bias.insert(name.substr(0, name.size() - 5) + ".weight");
  }
  for (const auto& [name, shape] : schema) {
    if (name.ends_with(".bias")) continue;
    const std::vector<double> weight = raw(dir, name);
    std::vector<double> folded_weight = weight;
    std::vector<double> folded_bias;
    if (with_bias.count(name)) {
      const std::string bn = batchnorm_key(name);
      const auto gamma = raw(dir, bn + ".weight");
      const auto beta = raw(dir, bn + ".bias");
      const auto mean = raw(dir, bn + ".running_mean");
      const auto var = raw(dir, bn + ".running_var");
      const size_t per_channel = weight.size() / gamma.size();
      for (size_t o = 0; o < gamma.size(); ++o) {
        const double scale = gamma[o] / std::sqrt(var[o] + 1e-5);
        for (size_t i = 0; i < per_channel; ++i) folded_weight[o * per_channel + i] *= scale;
        folded_bias.push_back(beta[o] - mean[o] * scale);
      }
    }
    auto compare = [&](const std::string& tensor, const std::vector<double>& expected) {
      const auto& actual = file.tensor(tensor).values;
      ASSERT_EQ(actual.size(), expected.size()) << tensor;
      for (size_t i = 0; i < expected.size(); ++i) {
        ASSERT_NEAR(actual[i], expected[i], relative_tolerance * std::abs(expected[i]) + 1e-7)
            << tensor << "[" << i << "]";
      }
    };
    compare(name, folded_weight);
    if (!folded_bias.empty()) compare(name.substr(0, name.size() - 7) + ".bias", folded_bias);
  }
}

std::vector<uint8_t> file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The message net::convert_dpsnet_checkpoint() throws, or "" if it converts.
std::string cpp_conversion_error(const std::string& path) {
  try {
    net::convert_dpsnet_checkpoint(file_bytes(path), false, path);
  } catch (const Error& error) {
    return error.what();
  }
  return "";
}

// Tensor for tensor, bit for bit, naming the first difference.
void expect_identical_tensors(const WeightsFile& cpp, const WeightsFile& python, const std::string& what) {
  ASSERT_EQ(cpp.tensors().size(), python.tensors().size()) << what;
  for (size_t t = 0; t < cpp.tensors().size(); ++t) {
    const WeightTensor& a = cpp.tensors()[t];
    const WeightTensor& b = python.tensors()[t];
    ASSERT_EQ(a.name, b.name) << what;
    ASSERT_EQ(a.shape, b.shape) << what << " " << a.name;
    ASSERT_EQ(a.values.size(), b.values.size()) << what << " " << a.name;
    for (size_t i = 0; i < a.values.size(); ++i) {
      ASSERT_EQ(std::bit_cast<uint32_t>(a.values[i]), std::bit_cast<uint32_t>(b.values[i]))
          << what << " " << a.name << "[" << i << "]: C++ " << a.values[i] << ", Python " << b.values[i];
    }
  }
}

// weights/convert_checkpoint.py (torch.load) is the oracle for the C++
// converter, on every flavour of checkpoint: legacy format with module. and
// num_batches_tracked, zip without num_batches_tracked, float16 storages, and
// non-contiguous views (strides, storage offsets, one shared storage, float64).
TEST(ConvertCheckpoint, CppAndPythonConvertersAgreeBitForBit) {
  if (!python_has_torch()) GTEST_SKIP() << "/usr/bin/python3 with torch and numpy is not available";
  TempDir dir;
  const std::string work = dir.file("");
  const std::string weights = (source_dir() / "weights").string();
  const std::string python = "/usr/bin/python3 ";
  const std::string convert = python + quoted(weights + "/convert_checkpoint.py") + " ";

  const CommandResult made =
      run_command(python + quoted(weights + "/tests_make_random_checkpoint.py") + " " + quoted(work));
  ASSERT_EQ(made.exit_code, 0) << made.output;

  struct Case {
    std::string checkpoint;
    bool fp16;
    std::string python_out;
    std::future<CommandResult> python_run;
  };
  std::vector<Case> cases;
  for (const char* checkpoint : {"legacy.pth.tar", "zip.pth", "fp16.pth", "strided.pth"}) {
    for (const bool fp16 : {false, true}) {
      const std::string out = dir.file(std::string(checkpoint) + (fp16 ? ".f16" : ".f32") + ".vkdpsw");
      cases.push_back(
          {checkpoint, fp16, out,
           std::async(std::launch::async, run_command,
                      convert + quoted(dir.file(checkpoint)) + " -o " + quoted(out) + (fp16 ? " --fp16" : ""))});
    }
  }
  for (Case& c : cases) {
    const std::string what = c.checkpoint + (c.fp16 ? " --fp16" : "");
    const CommandResult oracle = c.python_run.get();
    ASSERT_EQ(oracle.exit_code, 0) << what << ": " << oracle.output;
    const std::string path = dir.file(c.checkpoint);
    const std::vector<uint8_t> cpp_bytes =
        WeightsFile::serialize(WeightsHeader{}, net::convert_dpsnet_checkpoint(file_bytes(path), c.fp16, path), c.fp16);
    const std::vector<uint8_t> python_bytes = file_bytes(c.python_out);
    const WeightsFile cpp_file = WeightsFile::parse(cpp_bytes, what + " (C++)");
    const WeightsFile python_file = WeightsFile::parse(python_bytes, what + " (Python)");
    expect_identical_tensors(cpp_file, python_file, what);
    EXPECT_TRUE(cpp_bytes == python_bytes) << what << ": the files differ outside the tensors";
    net::validate_dpsnet_weights(cpp_file, what);
  }

  // Independently of both converters: the fold of the raw entries.
  const std::vector<uint8_t> legacy = file_bytes(dir.file("legacy.pth.tar"));
  const WeightsFile f32 = WeightsFile::parse(
      WeightsFile::serialize(WeightsHeader{}, net::convert_dpsnet_checkpoint(legacy, false, "legacy"), false),
      "legacy");
  EXPECT_EQ(f32.header().architecture, "dpsnet");
  EXPECT_EQ(f32.header().feature_channels, 32);
  expect_folded(f32, work, 1e-6);
  const std::vector<uint8_t> zip = file_bytes(dir.file("zip.pth"));
  const WeightsFile f16 = WeightsFile::parse(
      WeightsFile::serialize(WeightsHeader{}, net::convert_dpsnet_checkpoint(zip, true, "zip"), true), "zip");
  expect_folded(f16, work, 1.0 / 2048);

  // Both refuse the same checkpoints with the same words (Python's last line;
  // numpy may warn before it).
  for (const char* checkpoint : {"bad.pth", "nonfinite.pth", "negvar.pth"}) {
    const std::string path = dir.file(checkpoint);
    const CommandResult oracle = run_command(convert + quoted(path) + " -o " + quoted(dir.file("refused.vkdpsw")));
    EXPECT_EQ(oracle.exit_code, 2) << oracle.output;
    std::string last_line = oracle.output.substr(0, oracle.output.find_last_not_of('\n') + 1);
    last_line = last_line.substr(last_line.find_last_of('\n') + 1);
    EXPECT_EQ(cpp_conversion_error(path), last_line) << checkpoint;
  }
  // What only the zip reader sees: deflated entries convert to the same
  // weights; a missing or short storage record and a CRC mismatch are refused.
  EXPECT_TRUE(WeightsFile::serialize(
                  WeightsHeader{},
                  net::convert_dpsnet_checkpoint(file_bytes(dir.file("zip_deflated.pth")), false, "deflated"), false) ==
              WeightsFile::serialize(WeightsHeader{}, net::convert_dpsnet_checkpoint(zip, false, "zip"), false));
  EXPECT_NE(cpp_conversion_error(dir.file("zip_missing_storage.pth"))
                .find("zip_missing_storage.pth: storage 3 is used by a tensor but there is no zip/data/3"),
            std::string::npos);
  EXPECT_NE(cpp_conversion_error(dir.file("zip_short_storage.pth")).find("data/3 has "), std::string::npos);
  EXPECT_NE(cpp_conversion_error(dir.file("zip_bad_crc.pth")).find("cannot read the zip entry"), std::string::npos);

  EXPECT_NE(cpp_conversion_error(dir.file("bad.pth"))
                .find("bad.pth: not a DPSNet checkpoint: missing 5 keys (first: dres0.0.0.weight"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(dir.file("refused.vkdpsw")));
}

}  // namespace
}  // namespace vkdps
