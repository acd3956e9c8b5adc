// The kernel table (ops/conv_kernels.hpp), the choice it feeds DPSNet's weights through
// (net::ConvKernelChoice, with the tuning cache), and the tuning pass itself.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <optional>
#include <set>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include "gpu_test.hpp"
#include "net/conv_tuning.hpp"
#include "net/device_weights.hpp"
#include "ops/conv_kernels.hpp"
#include "ops/winograd_oc_lanes.hpp"

namespace vkdps::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using ops::ConvDevice;
using ops::ConvDeviceClass;
using ops::ConvKernel;
using ops::ConvLayout;
using ops::ConvProblem;

const ConvProblem kContext1{128, 128, 3, 1, 2, false};
const ConvProblem kDres{32, 32, 3, 1, 1, true};

// A cache file of one test's own, removed with it.
class CacheFile {
 public:
  explicit CacheFile(const std::string& name)
      : path_(fs::temp_directory_path() / ("vkdps_tuning_" + std::to_string(getpid()) + "_" + name + ".json")) {
    fs::remove(path_);
  }
  ~CacheFile() { fs::remove(path_); }
  std::string path() const { return path_.string(); }
  void write(const std::string& text) const { std::ofstream(path_) << text; }

 private:
  fs::path path_;
};

// The cache entry `vkdps tune` writes for this device, naming `kernel` for `problem`.
json entry_for(const vk::Device& device, const ConvProblem& problem, const ConvKernel& kernel) {
  std::string uuid;
  char hex[3];
  for (uint8_t byte : device.info().device_uuid) {
    std::snprintf(hex, sizeof hex, "%02x", byte);
    uuid += hex;
  }
  return {{"device_uuid", uuid},
          {"driver_id", static_cast<uint32_t>(device.info().driver_id)},
          {"driver_version", device.info().driver_version},
          {"driver_info", device.info().driver_info},
          {"subgroup", device.subgroup_size()},
          {"problem", ops::problem_name(problem)},
          {"kernel", ops::kernel_name(kernel)}};
}

std::string cache_text(const std::vector<json>& entries) {
  return json{{"format", "vkdps conv kernels"}, {"version", 1}, {"entries", entries}}.dump();
}

// A candidate of `problem` on this device other than its default, if it has one.
std::optional<ConvKernel> other_candidate(const ConvProblem& problem) {
  const auto candidates = ops::conv_candidates(problem, ops::conv_device(gpu().device()));
  if (candidates.size() < 2) return std::nullopt;
  return candidates[1];
}

TEST(ConvKernelTable, EveryRowStartsWithItsDefaultAndHoldsOnlyKernelsThatRunTheProblem) {
  const std::vector<ConvDevice> devices = {{ConvDeviceClass::Gpu, 32},
                                           {ConvDeviceClass::LavapipeMesa22, 8},
                                           {ConvDeviceClass::LavapipeMesa22, 16},
                                           {ConvDeviceClass::LavapipeLater, 8},
                                           {ConvDeviceClass::LavapipeLater, 16}};
  for (const ConvDevice& device : devices)
    for (const ConvProblem& p :
         {kContext1, kDres, ConvProblem{1, 128, 3, 1, 1, false}, ConvProblem{32, 1, 3, 1, 1, true},
          ConvProblem{32, 64, 3, 2, 1, false}, ConvProblem{128, 32, 1, 1, 1, false}}) {
      const auto row = ops::conv_candidates(p, device);
      ASSERT_FALSE(row.empty());
      EXPECT_EQ(ops::default_conv_kernel(p, device), row.front());
      for (const ConvKernel& k : row) {
        if (p.kernel != 3 || p.stride != 1 || p.out_channels <= 4) {
          EXPECT_EQ(k.layout, ConvLayout::Direct);
        }
        if (ops::is_oc_lanes_layout(k.layout)) {
          EXPECT_EQ(p.in_channels % 4, 0) << ops::problem_name(p);
        }
        if (p.is_3d && p.out_channels > 4) {
          EXPECT_NE(k.layout, ConvLayout::Direct) << "packed 3D outputs";
        }
        EXPECT_EQ(ops::parse_kernel_name(ops::kernel_name(k)), k);
      }
    }
}

// The defaults measured on each driver (bench/README.md, "Conv kernels by driver (Issue 40)").
TEST(ConvKernelTable, DefaultsFollowTheDriversMeasurements) {
  const ConvKernel f44{ConvLayout::WinogradOcLanes4x4}, f44_first{ConvLayout::WinogradOcLanes4x4, true};
  EXPECT_EQ(ops::default_conv_kernel(kContext1, {ConvDeviceClass::LavapipeMesa22, 16}), f44);
  EXPECT_EQ(ops::default_conv_kernel(kDres, {ConvDeviceClass::LavapipeMesa22, 8}), f44);
  EXPECT_EQ(ops::default_conv_kernel(kContext1, {ConvDeviceClass::LavapipeLater, 8}), f44_first);
  EXPECT_EQ(ops::default_conv_kernel(kDres, {ConvDeviceClass::LavapipeLater, 8}), f44_first);
  EXPECT_EQ(ops::default_conv_kernel(kContext1, {ConvDeviceClass::LavapipeLater, 16}), ConvKernel{ConvLayout::Direct});
  EXPECT_EQ(ops::default_conv_kernel(kDres, {ConvDeviceClass::LavapipeLater, 16}), ConvKernel{ConvLayout::Winograd2x2});
  EXPECT_EQ(ops::default_conv_kernel(kContext1, {ConvDeviceClass::Gpu, 32}), ConvKernel{ConvLayout::Winograd2x2});
  for (const ConvKernel& k : ops::conv_candidates(kContext1, {ConvDeviceClass::LavapipeLater, 16}))
    EXPECT_FALSE(ops::is_oc_lanes_layout(k.layout)) << "minutes of LLVM per pipeline at 16 lanes under Mesa 25";
}

TEST(ConvKernelTable, KernelNamesRoundTripAndUnknownOnesAreRefused) {
  EXPECT_EQ(ops::kernel_name({ConvLayout::WinogradOcLanes4x4, true}), "oc-lanes-4x4 weights-first");
  EXPECT_EQ(ops::parse_kernel_name("oc-lanes-4x4 weights-first"), (ConvKernel{ConvLayout::WinogradOcLanes4x4, true}));
  EXPECT_FALSE(ops::parse_kernel_name("direct weights-first"));
  EXPECT_FALSE(ops::parse_kernel_name("os.system"));
  EXPECT_EQ(ops::problem_name(kContext1), "2d 128->128 k3 s1 d2");
  EXPECT_EQ(ops::problem_name(kDres), "3d 32->32");
}

TEST_F(GpuTest, NoCacheFileRunsTheDefaults) {
  const CacheFile cache("absent");
  const net::ConvKernelChoice choice(gpu().device(), cache.path());
  EXPECT_EQ(choice.kernel(kContext1), ops::default_conv_kernel(kContext1, ops::conv_device(gpu().device())));
  EXPECT_FALSE(choice.is_tuned(kContext1));
}

TEST_F(GpuTest, ATunedEntryOfThisDeviceDriverAndWidthIsUsed) {
  const auto other = other_candidate(kContext1);
  if (!other) GTEST_SKIP() << "one candidate only";
  const CacheFile cache("this_driver");
  cache.write(cache_text({entry_for(gpu().device(), kContext1, *other)}));
  const net::ConvKernelChoice choice(gpu().device(), cache.path());
  EXPECT_EQ(choice.kernel(kContext1), *other);
  EXPECT_TRUE(choice.is_tuned(kContext1));
  EXPECT_EQ(choice.kernel(kDres), ops::default_conv_kernel(kDres, choice.device())) << "not tuned";
}

// A cache written under another driver version (or width, or device) is not used: a changed
// driver runs the defaults until it is tuned itself.
TEST_F(GpuTest, ACacheFromAnotherDriverVersionOrWidthIsNotUsed) {
  const auto other = other_candidate(kContext1);
  if (!other) GTEST_SKIP() << "one candidate only";
  for (const char* field : {"driver_info", "subgroup", "device_uuid", "driver_id"}) {
    json entry = entry_for(gpu().device(), kContext1, *other);
    if (std::string(field) == "driver_info") entry[field] = "Mesa 22.3.5 (LLVM 15.0.6)";
    if (std::string(field) == "subgroup") entry[field] = gpu().device().subgroup_size() * 2;
    if (std::string(field) == "device_uuid") entry[field] = std::string(32, '0');
    if (std::string(field) == "driver_id") entry[field] = 1;
    const CacheFile cache(std::string("foreign_") + field);
    cache.write(cache_text({entry}));
    const net::ConvKernelChoice choice(gpu().device(), cache.path());
    EXPECT_EQ(choice.kernel(kContext1), ops::default_conv_kernel(kContext1, choice.device())) << field;
  }
}

// A corrupt file, another format, a kernel the table does not list for the problem, a file far
// too large: never trusted, the defaults run, and a warning names the file.
TEST_F(GpuTest, ACorruptOrForeignCacheIsIgnoredWithAWarning) {
  const ConvKernel default_kernel = ops::default_conv_kernel(kContext1, ops::conv_device(gpu().device()));
  json wrong_type = entry_for(gpu().device(), kContext1, default_kernel);
  wrong_type["subgroup"] = "eight";
  const std::vector<std::pair<std::string, std::string>> files = {
      {"truncated", "{\"format\": \"vkdps conv kernels\", \"version\": 1, \"entries\": [{\"device_uu"},
      {"not_json", "\x89PNG\r\n\x1a\n"},
      {"other_format", R"({"format": "something else", "version": 1, "entries": []})"},
      {"future_version", R"({"format": "vkdps conv kernels", "version": 2, "entries": []})"},
      {"wrong_type", cache_text({wrong_type})},
      {"huge", std::string(5 << 20, ' ')}};
  for (const auto& [name, text] : files) {
    const CacheFile cache(name);
    cache.write(text);
    ::testing::internal::CaptureStderr();
    const net::ConvKernelChoice choice(gpu().device(), cache.path());
    const std::string warning = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(choice.kernel(kContext1), default_kernel) << name;
    EXPECT_NE(warning.find("ignoring the conv kernel cache " + cache.path()), std::string::npos)
        << name << ": " << warning;
  }
  // A kernel the table does not list for the problem (a 2D conv's entry naming direct for a 3D
  // one, say) is passed over without a warning: the file itself is sound.
  const CacheFile unlisted("unlisted");
  unlisted.write(cache_text({entry_for(gpu().device(), kDres, {ConvLayout::Direct})}));
  const net::ConvKernelChoice choice(gpu().device(), unlisted.path());
  EXPECT_EQ(choice.kernel(kDres), ops::default_conv_kernel(kDres, choice.device()));
}

// The pass itself at a small size: every candidate of every distinct DPSNet conv timed and
// checked against the default, the winners written, then used; another device's entries kept.
TEST_F(GpuTest, TuningTimesEveryCandidateAndKeepsTheWinners) {
  const CacheFile cache("tuned");
  json foreign = entry_for(gpu().device(), kContext1, {ConvLayout::Direct});
  foreign["device_uuid"] = std::string(32, 'f');
  cache.write(cache_text({foreign}));
  net::TuningOptions options;
  options.width = 128;
  options.height = 128;
  options.items = 2;
  options.repeats = 1;
  options.cache_path = cache.path();
  const net::TuningReport report = net::tune_conv_kernels(gpu(), options);
  EXPECT_TRUE(report.all_agree);
  const ops::ConvDevice device = ops::conv_device(gpu().device());
  size_t expected = 0;
  std::set<std::string> seen;
  for (const net::PlannedConv& planned : net::dpsnet_conv_plan())
    if (ops::conv_candidates(planned.problem, device).size() > 1 &&
        seen.insert(ops::problem_name(planned.problem)).second)
      ++expected;
  ASSERT_EQ(report.problems.size(), expected);
  const net::ConvKernelChoice choice(gpu().device(), cache.path());
  for (const net::ProblemTiming& p : report.problems) {
    EXPECT_EQ(p.candidates.size(), ops::conv_candidates(p.problem, device).size());
    for (const net::CandidateTiming& c : p.candidates) {
      EXPECT_GT(c.steady_ms, 0.0) << ops::problem_name(p.problem) << " " << ops::kernel_name(c.kernel);
      EXPECT_TRUE(c.agrees) << ops::problem_name(p.problem) << " " << ops::kernel_name(c.kernel) << ": "
                            << c.max_difference;
    }
    EXPECT_EQ(choice.kernel(p.problem), p.winner) << ops::problem_name(p.problem);
    EXPECT_TRUE(choice.is_tuned(p.problem));
  }
  std::ifstream in(cache.path());
  const json doc = json::parse(in);
  bool kept = false;
  for (const json& e : doc["entries"]) kept = kept || e["device_uuid"] == std::string(32, 'f');
  EXPECT_TRUE(kept) << "another device's entry was dropped";
}

}  // namespace
}  // namespace vkdps::testing
