// Every file under fuzz/regressions/<target>/ is an input the fuzz target
// fuzz/<target>.cpp once mishandled, by crashing or by accepting what must be
// rejected (see fuzz/README.md). Each must now be rejected with vkdps::Error
// by the calls that target makes. scripts/fuzz.sh replays them under the
// fuzzers' own sanitizers; this keeps them in the ordinary and the sanitizer
// test suites, which can also tell acceptance from rejection.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "io/npy.hpp"
#include "vkdps/io/scene.hpp"
#include "net/dpsnet_weights.hpp"
#include "source_dir.hpp"
#include "vkdps/error.hpp"
#include "weights/weights_file.hpp"

namespace vkdps {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    std::string pattern = (fs::temp_directory_path() / "vkdps_fuzz_regressions_XXXXXX").string();
    if (!mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void write_bytes(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

void write_tiny_image(const fs::path& path) {
  fs::create_directories(path.parent_path());
  ASSERT_TRUE(cv::imwrite(path.string(), cv::Mat(4, 4, CV_8UC3, cv::Scalar::all(128))));
}

// The scene targets' inputs are two text files joined by a NUL.
void load_scene_from(const fs::path& input, const fs::path& root, const fs::path& first, const fs::path& second) {
  const std::string bytes = read_bytes(input);
  const size_t nul = bytes.find('\0');
  write_bytes(root / first, bytes.substr(0, nul));
  write_bytes(root / second, nul == std::string::npos ? "" : bytes.substr(nul + 1));
  const io::Scene scene = io::load_scene(root.string());
  io::select_views(scene, "", {});
}

// What each fuzz target does with an input, without the fuzzing harness,
// expecting vkdps::Error.
using Check = std::function<void(const fs::path& input, const fs::path& scratch)>;

const std::map<std::string, Check>& checks() {
  static const std::map<std::string, Check> kChecks = {
      {"fuzz_weights_file",
       [](const fs::path& input, const fs::path&) {
         EXPECT_THROW(net::validate_dpsnet_weights(WeightsFile::load(input.string()), input.string()), Error);
       }},
      {"fuzz_torch_checkpoint",
       [](const fs::path& input, const fs::path&) {
         const std::string bytes = read_bytes(input);
         const std::vector<uint8_t> data(bytes.begin(), bytes.end());
         EXPECT_THROW(net::convert_dpsnet_checkpoint(data, false, input.string()), Error);
       }},
      {"fuzz_npy",
       [](const fs::path& input, const fs::path&) { EXPECT_THROW(npy_as_float(read_npy(input.string())), Error); }},
      {"fuzz_depth_readers",
       [](const fs::path& input, const fs::path& scratch) {
         for (const char* extension : {".npy", ".pfm", ".png"}) {
           const fs::path copy = scratch / (std::string("depth") + extension);
           fs::copy_file(input, copy);
           EXPECT_THROW(io::read_depth(copy.string()), Error) << "as " << extension;
         }
       }},
      {"fuzz_image",
       [](const fs::path& input, const fs::path&) { EXPECT_THROW(io::read_image(input.string()), Error); }},
      {"fuzz_demon_scene",
       [](const fs::path& input, const fs::path& scratch) {
         write_tiny_image(scratch / "0000.png");
         write_tiny_image(scratch / "0001.png");
         EXPECT_THROW(load_scene_from(input, scratch, "cam.txt", "poses.txt"), Error);
       }},
      {"fuzz_colmap_scene",
       [](const fs::path& input, const fs::path& scratch) {
         for (const char* name : {"00138.png", "00140.png", "00142.png"}) {
           write_tiny_image(scratch / "images" / name);
         }
         EXPECT_THROW(load_scene_from(input, scratch, "sparse/cameras.txt", "sparse/images.txt"), Error);
       }},
  };
  return kChecks;
}

TEST(FuzzRegressions, EveryInputIsRejectedWithError) {
  const fs::path root = source_dir() / "fuzz" / "regressions";
  ASSERT_TRUE(fs::is_directory(root)) << root;
  int count = 0;
  for (const fs::directory_entry& target : fs::directory_iterator(root)) {
    const std::string name = target.path().filename().string();
    const auto check = checks().find(name);
    if (check == checks().end()) {
      ADD_FAILURE() << "no check for the regressions of " << name << "; add one to this file";
      continue;
    }
    for (const fs::directory_entry& input : fs::directory_iterator(target.path())) {
      SCOPED_TRACE(input.path().string());
      const TempDir scratch;
      check->second(input.path(), scratch.path());
      ++count;
    }
  }
  EXPECT_GT(count, 0) << "no regression inputs under " << root;
}

}  // namespace
}  // namespace vkdps
