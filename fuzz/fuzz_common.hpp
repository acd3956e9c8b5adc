// Helpers shared by the fuzz targets. The readers under test take paths, so
// every target writes its input into files in a private scratch folder first.
//
// Contract checked by every target: hostile bytes may only ever make the
// readers throw vkdps::Error. Any other exception escapes the target and
// libFuzzer reports it as a crash, like a sanitizer finding or a timeout.
#pragma once

#include <stdlib.h>  // mkdtemp

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <string_view>
#include <utility>

namespace vkdps::fuzz {

namespace fs = std::filesystem;

// A failure of the harness itself, not of the code under test: stop loudly
// rather than let the fuzzer explore a broken setup.
[[noreturn]] inline void harness_failure(const std::string& what) {
  std::fprintf(stderr, "fuzz harness: %s\n", what.c_str());
  std::abort();
}

// A folder of its own for this process under $TMPDIR (scripts/fuzz.sh points
// it at tmpfs), removed when the process exits normally.
class ScratchDir {
 public:
  ScratchDir() {
    std::string pattern = (fs::temp_directory_path() / "vkdps_fuzz_XXXXXX").string();
    if (!mkdtemp(pattern.data())) harness_failure("cannot create a folder in " + pattern);
    path_ = pattern;
  }
  ~ScratchDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;

  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

inline const fs::path& scratch() {
  static const ScratchDir dir;
  return dir.path();
}

inline void write_file(const fs::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) harness_failure("cannot write " + path.string());
}

inline std::string_view as_text(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// Two files from one input: the bytes before the first NUL and those after it
// (empty when there is none). Text formats never contain NUL, so seeds are
// simply the two files joined by one.
inline std::pair<std::string_view, std::string_view> split_at_nul(std::string_view bytes) {
  const size_t nul = bytes.find('\0');
  if (nul == std::string_view::npos) return {bytes, {}};
  return {bytes.substr(0, nul), bytes.substr(nul + 1)};
}

// The scene loaders only check that the image files exist; they are real
// images all the same, so that a scene the fuzzer gets accepted is a scene
// the whole pipeline would accept.
inline constexpr int kTinyImageSide = 4;

inline void write_tiny_image(const fs::path& path) {
  const cv::Mat grey(kTinyImageSide, kTinyImageSide, CV_8UC3, cv::Scalar::all(128));
  if (!cv::imwrite(path.string(), grey)) harness_failure("cannot write " + path.string());
}

// A COLMAP workspace `name` in the scratch folder: in images/, tiny images named
// as in the bundled samples/hololens_00142 (which the COLMAP seeds describe); in
// sparse/, the model's cameras.txt and images.txt where the target fixes them.
inline fs::path colmap_workspace(const char* name, std::string_view cameras = {}, std::string_view images = {}) {
  const fs::path path = scratch() / name;
  fs::create_directories(path / "sparse");
  fs::create_directories(path / "images");
  for (const char* image : {"00138.png", "00140.png", "00142.png"}) write_tiny_image(path / "images" / image);
  if (!cameras.empty()) write_file(path / "sparse" / "cameras.txt", cameras);
  if (!images.empty()) write_file(path / "sparse" / "images.txt", images);
  return path;
}

}  // namespace vkdps::fuzz
