// End-to-end tests of the vkdps command line on the bundled real scenes:
// classic mode on both scene formats, DPSNet mode with a small random-weights
// file, every output read back and checked, eval on known metrics, convert,
// and each bad-input case with its exit code and message.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/wait.h>
#include <unistd.h>

#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/scene.hpp"
#include "io/metrics.hpp"
#include "io/npy.hpp"
#include "net/dpsnet_input.hpp"
#include "net/random_weights.hpp"
#include "recon/fusion.hpp"
#include "recon/pairs.hpp"
#include "source_dir.hpp"

namespace vkdps::testing {
namespace {

namespace fs = std::filesystem;

struct Result {
  int code = -1;
  std::string output;  // stdout and stderr together
};

Result vkdps(const std::string& args, const std::string& environment = "") {
  std::string command = environment + " " + std::string(VKDPS_CLI) + " " + args + " 2>&1";
  Result r;
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return r;
  char buffer[4096];
  size_t n;
  while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) r.output.append(buffer, n);
  int status = pclose(pipe);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::printf("$ vkdps %s\n%s(exit %d)\n", args.c_str(), r.output.c_str(), r.code);
  return r;
}

// The peak RSS a bounded input may cost the process: the readers' budgets
// (64 MiB for a pickle, 256 MiB for zip storages) plus the process itself. The
// same runs peak at 52-339 MiB in the normal build and up to 432 MiB under
// ASan + UBSan; unbounded, they took 1.3-1.5 GB and more.
constexpr long kPeakRssMib = 512;
// A process that constructed a DPSNet estimator, which creates the network's pipelines before
// anything can check a size: `reconstruct --size 8192x8192` peaked at 284 MiB in the normal
// build and 788 MiB under ASan + UBSan with synchronization validation (2026-12-24; 527 MiB
// with ASan's quarantine at 32 MiB), where every block lavapipe frees while compiling is held
// in quarantine. A fixed cost, not one that grows with what the input declares.
#if defined(__SANITIZE_ADDRESS__)
constexpr long kPeakRssWithPipelinesMib = 1024;
#else
constexpr long kPeakRssWithPipelinesMib = kPeakRssMib;
#endif

// `vkdps args` as its own process, with the most memory it held.
struct Measured {
  Result result;
  long peak_rss_mib = -1;
};

Measured vkdps_measured(const std::string& args) {
  Measured m;
  int out[2];
  if (::pipe(out) != 0) return m;
  const std::string command = "exec " + std::string(VKDPS_CLI) + " " + args;
  const pid_t child = ::fork();
  if (child == 0) {
    ::dup2(out[1], 1);
    ::dup2(out[1], 2);
    ::close(out[0]);
    ::execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(out[1]);
  char buffer[4096];
  for (ssize_t n; (n = ::read(out[0], buffer, sizeof buffer)) > 0;) m.result.output.append(buffer, n);
  ::close(out[0]);
  int status = 0;
  rusage usage{};
  ::wait4(child, &status, 0, &usage);
  m.result.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  m.peak_rss_mib = usage.ru_maxrss / 1024;
  std::printf("$ vkdps %s\n%s(exit %d, peak RSS %ld MiB)\n", args.c_str(), m.result.output.c_str(), m.result.code,
              m.peak_rss_mib);
  return m;
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("vkdps_cli_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string sample(const std::string& name) const { return source_dir().string() + "/samples/" + name; }

  // Copies a bundled scene so a test can break one of its files.
  std::string copy_scene(const std::string& name) {
    fs::path to = dir_ / ("scene_" + name);
    fs::copy(sample(name), to, fs::copy_options::recursive);
    for (auto& entry : fs::recursive_directory_iterator(to))
      fs::permissions(entry.path(), fs::perms::owner_write, fs::perm_options::add);
    return to.string();
  }

  fs::path dir_;
};

void write_text(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

// Every output of `vkdps run` is there, consistent across formats, and the PLY
// has one vertex per valid pixel.
void check_outputs(const std::string& out, const std::string& prefix, int width, int height,
                   double min_valid_fraction = 0.5) {
  auto npy = io::read_depth(out + "/" + prefix + ".npy");
  auto pfm = io::read_depth(out + "/" + prefix + ".pfm");
  auto png = io::read_depth(out + "/" + prefix + ".png");
  ASSERT_EQ(npy.width, width);
  ASSERT_EQ(npy.height, height);
  ASSERT_EQ(pfm.values.size(), npy.values.size());
  ASSERT_EQ(png.values.size(), npy.values.size());
  size_t valid = 0;
  for (size_t i = 0; i < npy.values.size(); ++i) {
    const float d = npy.values[i];
    ASSERT_TRUE(std::isfinite(d)) << "pixel " << i;
    ASSERT_GE(d, 0.0f);
    ASSERT_EQ(pfm.values[i], d) << "pfm and npy differ at pixel " << i;
    if (d > 0 && d < 65.0f) {
      ASSERT_NEAR(png.values[i], d, 0.0005 + 1e-6) << "png and npy differ at pixel " << i;
    }
    valid += d > 0;
  }
  std::printf("[valid] %s: %zu of %zu pixels (%.4f)\n", prefix.c_str(), valid, npy.values.size(),
              static_cast<double>(valid) / npy.values.size());
  EXPECT_GE(valid, min_valid_fraction * npy.values.size()) << "too few pixels have a depth";
  cv::Mat colour = cv::imread(out + "/" + prefix + "_color.png", cv::IMREAD_COLOR);
  ASSERT_FALSE(colour.empty());
  EXPECT_EQ(colour.rows, height);
  EXPECT_GT(colour.cols, width);  // the colour bar widens it
  cv::Scalar mean, stddev;
  cv::meanStdDev(colour, mean, stddev);
  EXPECT_GT(stddev[0] + stddev[1] + stddev[2], 10.0) << "the colour map is flat";

  std::string ply = out + "/" + (prefix == "depth" ? "points.ply" : prefix + "_points.ply");
  std::ifstream in(ply, std::ios::binary);
  ASSERT_TRUE(in) << ply;
  std::string line, header;
  size_t vertices = 0;
  while (std::getline(in, line)) {
    header += line + "\n";
    if (line.rfind("element vertex ", 0) == 0) vertices = std::stoul(line.substr(15));
    if (line == "end_header") break;
  }
  EXPECT_NE(header.find("format binary_little_endian 1.0"), std::string::npos);
  EXPECT_EQ(vertices, valid);
  const auto body_start = in.tellg();
  in.seekg(0, std::ios::end);
  EXPECT_EQ(static_cast<size_t>(in.tellg() - body_start), vertices * (3 * 4 + 3)) << "vertex data size";
}

// A confidence map (BASE.npy, BASE.png) of the depth map's size: values in
// [0, 1], 0 where the depth is invalid, spread over at least min_spread, the
// PNG the same * 255.
void check_confidence(const std::string& base, const std::string& depth_path, float min_spread = 0.2f) {
  const auto confidence = io::read_depth(base + ".npy");
  const auto depth = io::read_depth(depth_path);
  ASSERT_EQ(confidence.width, depth.width);
  ASSERT_EQ(confidence.height, depth.height);
  cv::Mat png = cv::imread(base + ".png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(png.type(), CV_8UC1);
  float lo = 1, hi = 0;
  for (size_t i = 0; i < confidence.values.size(); ++i) {
    const float c = confidence.values[i];
    ASSERT_TRUE(c >= 0 && c <= 1.0f + 1e-6f) << c;
    if (depth.values[i] == 0) {
      ASSERT_EQ(c, 0.0f);
    } else {
      lo = std::min(lo, c);
      hi = std::max(hi, c);
    }
    ASSERT_NEAR(png.data[i], c * 255, 0.51);
  }
  EXPECT_GE(hi - lo, min_spread) << "the confidence is flat";
}

io::DepthMetrics parse_metrics(const std::string& json_text) {
  auto j = nlohmann::json::parse(json_text.substr(json_text.find('{')));
  io::DepthMetrics m;
  m.abs_rel = j.at("abs_rel");
  m.a1 = j.at("a1");
  m.rmse = j.at("rmse");
  m.valid_pixels = j.at("valid_pixels");
  m.scale = j.at("scale");
  return m;
}

TEST_F(CliTest, DevicesListsLavapipe) {
  auto r = vkdps("devices");
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("llvmpipe"), std::string::npos);
}

// `vkdps tune` at DPSNet's smallest size: a table of every candidate with the winners marked, the cache
// written where VKDPS_CACHE_DIR says, and then a DPSNet run that reads it; a bad size is
// refused with exit 2 before any device work.
TEST_F(CliTest, TuneTimesTheCandidatesAndKeepsTheWinners) {
  const std::string cache = "VKDPS_CACHE_DIR=" + path("cache");
  auto r = vkdps("tune --size 128x128", cache);
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("3d 32->32"), std::string::npos);
  EXPECT_NE(r.output.find("chosen"), std::string::npos);
  EXPECT_EQ(r.output.find("DISAGREES"), std::string::npos);
  EXPECT_TRUE(fs::exists(path("cache") + "/conv_kernels.json"));
  ASSERT_EQ(vkdps("make-weights --random " + path("w.vkdpsw")).code, 0);
  auto run = vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --weights " + path("w.vkdpsw") +
                       " --size 128x128 --labels 8 --quiet",
                   cache);
  EXPECT_EQ(run.code, 0);
  EXPECT_EQ(run.output.find("ignoring the conv kernel cache"), std::string::npos);
  for (const char* size : {"0x64", "96x64"}) {
    auto bad = vkdps(std::string("tune --size ") + size, cache);
    EXPECT_EQ(bad.code, 2);
    EXPECT_NE(bad.output.find(size), std::string::npos);
  }
}

// The CLI inherits the suite's environment, so every run here is validated and
// a validation message would fail the test (the CLI also exits 1 on one).
TEST_F(CliTest, RunsUnderTheValidationLayer) {
  auto r = vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") +
                 " --method classic --size 160x128 --labels 8 --quiet");
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("Khronos validation layer on"), std::string::npos);
}

TEST_F(CliTest, ClassicOnDemonSceneMeetsQualityTarget) {
  auto r = vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic");
  ASSERT_EQ(r.code, 0);
  for (const char* stage : {"load", "device", "sweep", "write", "classic on"})
    EXPECT_NE(r.output.find(stage), std::string::npos) << "no progress line for " << stage;
  check_outputs(path("out"), "depth", 640, 480);
  auto e = vkdps("eval " + path("out/depth.npy") + " " + sample("mvs_test_00000/0000.npy") + " --json");
  ASSERT_EQ(e.code, 0);
  auto m = parse_metrics(e.output);
  // The figures the README states (abs_rel 0.1429, a1 0.7984 since the depth is
  // the parabola-refined peak label; 0.1666 / 0.7705 with the soft-argmin), with a
  // margin for other devices' rounding only.
  EXPECT_LE(m.abs_rel, 0.146);
  EXPECT_GE(m.a1, 0.794);
}

TEST_F(CliTest, ClassicOnColmapSceneWithViewSelection) {
  auto r = vkdps("run " + sample("hololens_00142") + " -o " + path("out") +
                 " --method classic --ref 00142.png --src 00140.png --src 00138.png --labels 48 --quiet");
  ASSERT_EQ(r.code, 0);
  EXPECT_EQ(r.output.find("[ "), std::string::npos) << "--quiet printed progress lines";
  check_outputs(path("out"), "depth", 540, 360);
  check_confidence(path("out/confidence"), path("out/depth.npy"));
  auto e = vkdps("eval " + path("out/depth.png") + " " + sample("hololens_00142/depth/00142.png") + " --json");
  ASSERT_EQ(e.code, 0);
  // Measured abs_rel 0.6620, a1 0.5293 with the parabola-refined peak label
  // (1.3187 / 0.5540 with the soft-argmin): sources two and four frames back give
  // the classical sweep little baseline, and the outliers beyond the true depth
  // dominate abs_rel.
  auto m = parse_metrics(e.output);
  EXPECT_LE(m.abs_rel, 0.67);
  EXPECT_GE(m.a1, 0.524);
}

// A COLMAP model with two cameras: the sources are re-rendered through a second,
// zoomed camera (longer focal lengths, principal point moved), exactly as that
// camera would have seen the scene from the same pose, and given that camera in
// cameras.txt. The depth must be as good as with the original camera; using the
// reference's intrinsics for the sources would misalign every plane.
TEST_F(CliTest, ColmapSceneWithAZoomedSourceCamera) {
  const std::string scene = copy_scene("hololens_00142");
  const double f = 495.567757, fy = 495.481963, cx = 269.502897, cy = 169.194112;
  const double f2 = 1.12 * f, fy2 = 1.12 * fy, cx2 = cx - 9.5, cy2 = cy + 6.25;
  // New pixel = K2 K1^-1 old pixel (same centre and orientation, another camera).
  const cv::Matx33d K1(f, 0, cx, 0, fy, cy, 0, 0, 1), K2(f2, 0, cx2, 0, fy2, cy2, 0, 0, 1);
  for (const char* name : {"00140.png", "00138.png"}) {
    const std::string file = scene + "/images/" + name;
    cv::Mat original = cv::imread(file, cv::IMREAD_COLOR), zoomed;
    ASSERT_FALSE(original.empty()) << file;
    cv::warpPerspective(original, zoomed, cv::Mat(K2 * K1.inv()), original.size(), cv::INTER_CUBIC,
                        cv::BORDER_REPLICATE);
    ASSERT_TRUE(cv::imwrite(file, zoomed));
  }
  char camera2[160];
  std::snprintf(camera2, sizeof(camera2), "2 PINHOLE 540 360 %.6f %.6f %.6f %.6f\n", f2, fy2, cx2, cy2);
  std::ifstream cameras_in(scene + "/sparse/cameras.txt");
  std::string cameras((std::istreambuf_iterator<char>(cameras_in)), std::istreambuf_iterator<char>());
  write_text(scene + "/sparse/cameras.txt", cameras + camera2);
  std::ifstream images_in(scene + "/sparse/images.txt");
  std::string images, line;
  while (std::getline(images_in, line)) {
    // IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME: the sources switch to camera 2.
    for (const char* name : {"00140.png", "00138.png"}) {
      const std::string tail = std::string(" 1 ") + name;
      if (line.size() > tail.size() && line.compare(line.size() - tail.size(), tail.size(), tail) == 0)
        line = line.substr(0, line.size() - tail.size()) + " 2 " + name;
    }
    images += line + "\n";
  }
  write_text(scene + "/sparse/images.txt", images);

  auto r = vkdps("run " + scene + " -o " + path("out") +
                 " --method classic --ref 00142.png --src 00140.png --src 00138.png --labels 48 --quiet");
  ASSERT_EQ(r.code, 0);
  auto e = vkdps("eval " + path("out/depth.png") + " " + sample("hololens_00142/depth/00142.png") + " --json");
  ASSERT_EQ(e.code, 0);
  // The original camera gives abs_rel 0.6620, a1 0.5293 (previous test); the
  // zoomed sources see a little less of the scene and were resampled once
  // (measured 0.8957 / 0.5146).
  auto m = parse_metrics(e.output);
  EXPECT_LE(m.abs_rel, 0.93);
  EXPECT_GE(m.a1, 0.51);
}

TEST_F(CliTest, DpsnetWithRandomWeightsAndInitialDepth) {
  WeightsFile::save(path("random.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  auto r = vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --weights " + path("random.vkdpsw") +
                 " --size 160x128 --labels 8 --also-initial");
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("dpsnet on"), std::string::npos);
  for (const char* stage : {"features:", "cost volume:", "3d network:", "aggregation:", "regression:", "write:"})
    EXPECT_NE(r.output.find(stage), std::string::npos) << "no progress line for " << stage;
  // These inputs give 20415 and 20418 of 20480 valid pixels on lavapipe.
  check_outputs(path("out"), "depth", 160, 128, 0.99);
  check_outputs(path("out"), "initial_depth", 160, 128, 0.99);
}

std::string file_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

bool python_has_torch() { return std::system("/usr/bin/python3 -c 'import torch, numpy' >/dev/null 2>&1") == 0; }

// The released checkpoint's flavour (legacy format, module. keys,
// num_batches_tracked) converted by vkdps, with no Python reachable, gives
// the file the Python converter gave, and DPSNet's depth from it, from that
// file and from the checkpoint itself is the same to the last bit.
TEST_F(CliTest, ConvertThenRun) {
  if (!python_has_torch()) GTEST_SKIP() << "/usr/bin/python3 with torch is needed to make the checkpoints";
  ASSERT_EQ(std::system(("/usr/bin/python3 " + source_dir().string() + "/weights/tests_make_random_checkpoint.py " +
                         path("ckpt") + " > /dev/null")
                            .c_str()),
            0);
  ASSERT_EQ(std::system(("/usr/bin/python3 " + source_dir().string() + "/weights/convert_checkpoint.py " +
                         path("ckpt/legacy.pth.tar") + " -o " + path("python.vkdpsw") + " > /dev/null")
                            .c_str()),
            0);
  // The converter used to start /usr/bin/python3, or VKDPS_PYTHON: neither may be needed now.
  auto c = vkdps("convert " + path("ckpt/legacy.pth.tar") + " -o " + path("converted.vkdpsw"),
                 "PATH=/nonexistent VKDPS_PYTHON=/nonexistent");
  ASSERT_EQ(c.code, 0);
  EXPECT_NE(c.output.find("wrote " + path("converted.vkdpsw") +
                          ": 151 tensors, 4,185,760 parameters, 16,754,880 bytes (float32)"),
            std::string::npos);
  EXPECT_TRUE(file_text(path("converted.vkdpsw")) == file_text(path("python.vkdpsw")));
  auto bad = vkdps("convert " + path("ckpt/bad.pth") + " -o " + path("bad.vkdpsw"));
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.output.find("bad.pth: not a DPSNet checkpoint: missing 5 keys"), std::string::npos);
  EXPECT_FALSE(fs::exists(path("bad.vkdpsw")));

  std::string depth;
  for (const char* weights : {"python.vkdpsw", "converted.vkdpsw", "ckpt/legacy.pth.tar"}) {
    const std::string out = path(std::string("out_") + fs::path(weights).filename().string());
    auto r = vkdps("run " + sample("hololens_00142") + " -o " + out + " --weights " + path(weights) +
                   " --size 128x128 --labels 4 -q");
    ASSERT_EQ(r.code, 0) << weights;
    // Untrained random weights put many pixels beyond the farthest plane; these
    // inputs give 6975 of 16384 valid pixels (0.4257) on lavapipe.
    check_outputs(out, "depth", 128, 128, 0.42);
    const std::string this_depth = file_text(out + "/depth.npy");
    if (depth.empty()) depth = this_depth;
    EXPECT_TRUE(this_depth == depth) << "the depth from " << weights << " differs from the Python-converted weights'";
  }
}

// Checkpoints whose pickles call eval, system or Popen when torch.load opens
// them (tests/make_crafted_checkpoints.py): vkdps refuses each, naming the
// global, and nothing runs, whether converting or running on them directly.
TEST_F(CliTest, CraftedCheckpointsAreRefusedWithoutRunningAnything) {
  const std::string marker = path("pwned");
  const int made = std::system(("/usr/bin/python3 " + source_dir().string() + "/tests/make_crafted_checkpoints.py " +
                                path("crafted") + " " + marker)
                                   .c_str());
  if (made != 0 && !fs::exists("/usr/bin/python3")) GTEST_SKIP() << "/usr/bin/python3 assembles the files";
  ASSERT_EQ(made, 0);
  const std::pair<const char*, const char*> kPayloads[] = {{"eval", "builtins.eval"},     {"system", "posix.system"},
                                                           {"popen", "subprocess.Popen"}, {"nested", "posix.system"},
                                                           {"stack_global", "os.system"}, {"inst", "os.system"}};
  int checked = 0;
  for (const auto& [payload, global] : kPayloads) {
    for (const char* format : {"legacy", "zip"}) {
      const std::string file = path("crafted/" + std::string(payload) + "." + format + ".pth");
      ASSERT_TRUE(fs::exists(file)) << file;
      const std::string refusal = file + (std::string(format) == "zip" ? ": archive/data.pkl" : "") + ": byte ";
      auto c = vkdps("convert " + file + " -o " + path("crafted.vkdpsw"));
      EXPECT_EQ(c.code, 2) << file;
      EXPECT_NE(c.output.find(refusal), std::string::npos) << c.output;
      EXPECT_NE(c.output.find("the pickle references the global " + std::string(global) + ","), std::string::npos)
          << c.output;
      EXPECT_FALSE(fs::exists(path("crafted.vkdpsw")));
      auto r = vkdps("run " + sample("hololens_00142") + " -o " + path("out") + " --weights " + file + " -q");
      EXPECT_EQ(r.code, 2) << file;
      EXPECT_NE(r.output.find("the pickle references the global " + std::string(global) + ","), std::string::npos)
          << r.output;
      EXPECT_FALSE(fs::exists(path("out/depth.npy")));
      EXPECT_FALSE(fs::exists(marker)) << "the payload of " << file << " ran";
      ++checked;
    }
  }
  EXPECT_EQ(checked, 12);
}

// Small checkpoints that re-use memoised values or name huge deflated
// storages (tests/make_hostile_checkpoints.py; unbounded, each takes 1-6 GB):
// refused with exit 2 naming the file and the budget, within a stated peak
// RSS, whether converted or run on directly.
TEST_F(CliTest, HostileCheckpointsStayInTheirMemoryBudget) {
  if (!fs::exists("/usr/bin/python3")) GTEST_SKIP() << "/usr/bin/python3 assembles the files";
  ASSERT_EQ(std::system(
                ("/usr/bin/python3 " + source_dir().string() + "/tests/make_hostile_checkpoints.py " + path("hostile"))
                    .c_str()),
            0);
  const std::pair<const char*, const char*> kCases[] = {
      {"memo_sets", "MiB of memory after"},
      {"memo_dict_keys", "MiB of memory after"},
      {"memo_persid", "MiB of memory after"},
      {"zip_unviewed", "a storage more than 4 times larger than its views is refused"},
      {"zip_over_budget", "the storages add up to more than"},
  };
  for (const auto& [name, message] : kCases) {
    const std::string file = path("hostile/" + std::string(name) + ".pth");
    for (const std::string& command :
         {"convert " + file + " -o " + path("w.vkdpsw"),
          "run " + sample("hololens_00142") + " -o " + path("out") + " --weights " + file + " -q"}) {
      const Measured m = vkdps_measured(command);
      EXPECT_EQ(m.result.code, 2) << command;
      EXPECT_NE(m.result.output.find(file + ": "), std::string::npos) << m.result.output;
      EXPECT_NE(m.result.output.find(message), std::string::npos) << m.result.output;
      EXPECT_LT(m.peak_rss_mib, kPeakRssMib) << command;
      EXPECT_FALSE(fs::exists(path("w.vkdpsw")));
      EXPECT_FALSE(fs::exists(path("out/depth.npy")));
    }
  }
}

// The width and height of each depth-like output of `vkdps run` in `out`.
std::vector<std::pair<int, int>> output_sizes(const std::string& out) {
  std::vector<std::pair<int, int>> sizes;
  for (const char* name : {"depth.npy", "depth.pfm", "confidence.npy"}) {
    const auto map = io::read_depth(out + "/" + name);
    sizes.emplace_back(map.width, map.height);
  }
  for (const char* name : {"depth.png", "confidence.png"}) {
    const auto size = io::read_image_size(out + "/" + name);
    sizes.emplace_back(size.width, size.height);
  }
  return sizes;
}

// `run` writes its outputs as one set: a full disk fails naming the errno and
// leaves the folder's previous set as it was; a kill -9 at any moment leaves
// either the old set or the new one, never a mix.
TEST_F(CliTest, RunReplacesItsOutputsAsOneSet) {
  const std::string out = path("small");
  fs::create_directories(out);
  if (std::system(("mount -t tmpfs -o size=3m tmpfs " + out + " 2>/dev/null").c_str()) != 0) {
    GTEST_SKIP() << "cannot mount a small tmpfs here (not root?)";
  }
  struct Unmount {
    std::string folder;
    ~Unmount() { std::system(("umount " + folder).c_str()); }
  } unmount{out};
  const std::string run = "run " + sample("hololens_00142") + " --method classic -q -o " + out;
  ASSERT_EQ(vkdps(run + " --size 128x128").code, 0);
  const std::string old_depth = file_text(out + "/depth.npy");
  auto full = vkdps(run);  // 4.7 MB of outputs in 3 MB
  EXPECT_EQ(full.code, 1);
  EXPECT_NE(full.output.find("No space left on device"), std::string::npos) << full.output;
  EXPECT_EQ(file_text(out + "/depth.npy"), old_depth);
  EXPECT_EQ(output_sizes(out), (std::vector<std::pair<int, int>>(5, {128, 128})));
  size_t entries = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(out)) ++entries;
  EXPECT_EQ(entries, 7u) << "no staging folder or temporary is left";

  // kill -9 while the new set is computed and written.
  const std::string folder = path("killed");
  ASSERT_EQ(vkdps("run " + sample("hololens_00142") + " --method classic -q --size 128x128 -o " + folder).code, 0);
  for (const int milliseconds : {300, 900, 1300, 1500, 1600, 1700}) {
    const pid_t child = ::fork();
    if (child == 0) {
      ::execl(VKDPS_CLI, VKDPS_CLI, "run", sample("hololens_00142").c_str(), "--method", "classic", "-q", "-o",
              folder.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    ::usleep(milliseconds * 1000);
    ::kill(child, SIGKILL);
    ::waitpid(child, nullptr, 0);
    const auto sizes = output_sizes(folder);
    // A mix only where the kill fell among the renames: its staging folder, marked, holds the
    // rest of the set, which the next run moves in (StagedOutputs.ReplacesTheOldSetOnlyWhenCommitted).
    if (!std::all_of(sizes.begin(), sizes.end(), [&](const auto& s) { return s == sizes.front(); })) {
      bool committing = false;
      for (const auto& entry : fs::directory_iterator(folder)) committing |= fs::exists(entry.path() / ".committing");
      EXPECT_TRUE(committing) << "a mix of old and new outputs after a kill at " << milliseconds << " ms";
    }
  }
  // The next run removes the staging folders the killed ones left.
  ASSERT_EQ(vkdps("run " + sample("hololens_00142") + " --method classic -q --size 128x128 -o " + folder).code, 0);
  for (const auto& entry : fs::directory_iterator(folder))
    EXPECT_NE(entry.path().filename().string().rfind(".vkdps-staging-", 0), 0u) << entry.path();
}

// A folder the file system will not create is named with the errno's text,
// exit 1, before the work, and never reported as an internal error.
TEST_F(CliTest, AnUncreatableOutputFolderIsNamed) {
  if (!fs::is_directory("/proc/self")) GTEST_SKIP() << "no /proc";
  const Result r = vkdps("run " + sample("hololens_00142") + " --method classic -o /proc/vkdps_out");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("vkdps: /proc/vkdps_out: cannot create the output folder: "), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("internal error"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("device "), std::string::npos) << "refused before the device is opened";
}

TEST_F(CliTest, EvalReportsKnownMetrics) {
  // gt 2 m everywhere except an invalid row; pred 10% too far on the left half, exact on the right.
  const size_t w = 20, h = 10;
  std::vector<float> gt(w * h, 2.0f), pred(w * h);
  for (size_t x = 0; x < w; ++x) gt[x] = 0.0f;
  for (size_t y = 0; y < h; ++y)
    for (size_t x = 0; x < w; ++x) pred[y * w + x] = x < w / 2 ? 2.2f : 2.0f;
  write_npy_f32(path("gt.npy"), {h, w}, gt.data());
  write_npy_f32(path("pred.npy"), {h, w}, pred.data());
  auto r = vkdps("eval " + path("pred.npy") + " " + path("gt.npy") + " --json");
  ASSERT_EQ(r.code, 0);
  auto m = parse_metrics(r.output);
  EXPECT_EQ(m.valid_pixels, (h - 1) * w);
  EXPECT_NEAR(m.abs_rel, 0.05, 1e-6);  // half the pixels at 0.1
  EXPECT_NEAR(m.rmse, std::sqrt(0.5 * 0.04), 1e-6);
  EXPECT_NEAR(m.a1, 1.0, 1e-12);
  auto table = vkdps("eval " + path("pred.npy") + " " + path("gt.npy") + " --max-depth 1.5");
  EXPECT_EQ(table.code, 2) << "no ground-truth pixel inside the range must be an error";

  // A prediction in a model's units (here 1/3 of metres) scored after median alignment.
  std::vector<float> model_units(w * h);
  for (size_t i = 0; i < model_units.size(); ++i) model_units[i] = 2.0f / 3;
  write_npy_f32(path("units.npy"), {h, w}, model_units.data());
  r = vkdps("eval " + path("units.npy") + " " + path("gt.npy") + " --align median --json");
  ASSERT_EQ(r.code, 0);
  const auto aligned = nlohmann::json::parse(r.output);
  EXPECT_NEAR(aligned.at("abs_rel").get<double>(), 0, 1e-6);
  EXPECT_NEAR(aligned.at("scale").get<double>(), 3, 1e-5);
  r = vkdps("eval " + path("units.npy") + " " + path("gt.npy") + " --json");
  EXPECT_NEAR(nlohmann::json::parse(r.output).at("abs_rel").get<double>(), 2.0 / 3, 1e-6) << "no alignment by default";
}

// ---------------------------------------------------------------- bad input: exit 2 with a message naming the fault

// The error is the last line of the output, one line starting "vkdps: " (progress lines may precede it).
void expect_error(const Result& r, int code, const std::string& fragment) {
  EXPECT_EQ(r.code, code);
  std::string text = r.output;
  while (!text.empty() && text.back() == '\n') text.pop_back();
  const std::string last = text.substr(text.rfind('\n') == std::string::npos ? 0 : text.rfind('\n') + 1);
  EXPECT_EQ(last.rfind("vkdps", 0), 0u) << "the last line should be the error message: " << last;
  EXPECT_NE(last.find(fragment), std::string::npos) << "message should mention '" << fragment << "': " << last;
}

// Weights that are finite but no trained network's are not reported as a
// depth map with 100% valid pixels and nothing said: all-zero weights give
// one depth everywhere (a warning); weights scaled by 1e12, which would
// overflow inside the forward and give one depth too, are refused by name.
TEST_F(CliTest, WeightsThatGiveNoDepthAreReported) {
  const std::string run = "run " + sample("hololens_00142") + " --size 128x128 --labels 16 -o " + path("out") + " -q";
  std::vector<WeightTensor> zero = net::random_dpsnet_weights(5).tensors();
  for (auto& tensor : zero) std::fill(tensor.values.begin(), tensor.values.end(), 0.0f);
  WeightsFile::save(path("zero.vkdpsw"), WeightsHeader{}, zero, false);
  const Result r = vkdps(run + " --weights " + path("zero.vkdpsw"));
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("vkdps: warning: every valid pixel has the same depth"), std::string::npos) << r.output;

  std::vector<WeightTensor> scaled = net::random_dpsnet_weights(5).tensors();
  for (auto& tensor : scaled)
    for (float& value : tensor.values) value *= 1e12f;
  WeightsFile::save(path("scaled.vkdpsw"), WeightsHeader{}, scaled, false);
  fs::remove_all(path("out"));
  expect_error(vkdps(run + " --weights " + path("scaled.vkdpsw")), 2, "a trained network's folded weights stay within");
  EXPECT_FALSE(fs::exists(path("out/depth.npy")));

  // Scaled by 1e5 the weights pass that bound but still overflow float32 in
  // the forward: the ReLUs keep the NaNs (as PyTorch's do), and the forward's
  // finiteness checks refuse it, naming the stage where it happened.
  std::vector<WeightTensor> overflowing = net::random_dpsnet_weights(5).tensors();
  for (auto& tensor : overflowing)
    for (float& value : tensor.values) value *= 1e5f;
  WeightsFile::save(path("overflowing.vkdpsw"), WeightsHeader{}, overflowing, false);
  expect_error(vkdps(run + " --weights " + path("overflowing.vkdpsw")), 2,
               "the forward's values went non-finite in its features stage");
  EXPECT_FALSE(fs::exists(path("out/depth.npy")));
  // Only the context network's weights scaled (by 3e6, still under the bound
  // for these): the features and the 3D network stay finite, and the
  // aggregation stage is named.
  std::vector<WeightTensor> late = net::random_dpsnet_weights(5).tensors();
  for (auto& tensor : late)
    if (tensor.name.rfind("convs.", 0) == 0)
      for (float& value : tensor.values) value *= 3e6f;
  WeightsFile::save(path("late.vkdpsw"), WeightsHeader{}, late, false);
  expect_error(vkdps(run + " --weights " + path("late.vkdpsw")), 2,
               "the forward's values went non-finite in its aggregation stage");
}

TEST_F(CliTest, MissingSceneFolder) {
  expect_error(vkdps("run " + path("nowhere") + " -o " + path("out") + " --method classic"), 2, "nowhere");
  EXPECT_FALSE(fs::exists(path("out")));
}

TEST_F(CliTest, MalformedCamTxtNamesFileAndLine) {
  std::string scene = copy_scene("mvs_test_00000");
  write_text(scene + "/cam.txt", "570 0 320\n0 570 oops\n0 0 1\n");
  expect_error(vkdps("run " + scene + " -o " + path("out") + " --method classic"), 2, "cam.txt:2");
}

TEST_F(CliTest, PoseCountMismatch) {
  std::string scene = copy_scene("mvs_test_00000");
  std::ifstream in(scene + "/poses.txt");
  std::string first;
  std::getline(in, first);
  in.close();
  write_text(scene + "/poses.txt", first + "\n");
  expect_error(vkdps("run " + scene + " -o " + path("out") + " --method classic"), 2, "poses.txt");
}

TEST_F(CliTest, UnknownReferenceName) {
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic --ref 9999.jpg"), 2,
               "9999.jpg");
}

TEST_F(CliTest, UnsupportedColmapCameraModel) {
  std::string scene = copy_scene("hololens_00142");
  write_text(scene + "/sparse/cameras.txt", "1 SIMPLE_RADIAL 540 360 495.5 269.5 169.2 0.01\n");
  expect_error(vkdps("run " + scene + " -o " + path("out") + " --method classic"), 2, "SIMPLE_RADIAL");
}

TEST_F(CliTest, SingleImageScene) {
  std::string scene = copy_scene("mvs_test_00000");
  fs::remove(scene + "/0001.jpg");
  std::ifstream in(scene + "/poses.txt");
  std::string first;
  std::getline(in, first);
  in.close();
  write_text(scene + "/poses.txt", first + "\n");
  expect_error(vkdps("run " + scene + " -o " + path("out") + " --method classic"), 2, "only one image");
}

TEST_F(CliTest, CorruptImage) {
  std::string scene = copy_scene("mvs_test_00000");
  write_text(scene + "/0001.jpg", "this is not a jpeg");
  expect_error(vkdps("run " + scene + " -o " + path("out") + " --method classic"), 2, "0001.jpg");
}

// An output path that exists as anything but a regular file (or, for a folder, a directory)
// is refused before any work, and left as it was: writing a temporary file and renaming it
// over the path would turn a device, a FIFO or a symbolic link into a regular file.
TEST_F(CliTest, OutputsNeverReplaceWhatIsNotARegularFile) {
  const std::string fifo = path("fifo"), link = path("link"), target = path("target"), file = path("file");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  std::ofstream(target) << "kept";
  fs::create_symlink(target, link);
  std::ofstream(file) << "kept";
  auto unchanged = [](const std::string& p) {
    std::ifstream in(p);
    return std::string(std::istreambuf_iterator<char>(in), {}) == "kept";
  };
  // The checkpoint does not exist: the output is checked first.
  expect_error(vkdps("convert " + path("none.pth") + " -o " + fifo), 2, fifo + ": exists and is a FIFO");
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(fifo)));
  expect_error(vkdps("convert " + path("none.pth") + " -o " + link), 2, link + ": exists and is a symbolic link");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(link)));
  EXPECT_TRUE(unchanged(target));
  expect_error(vkdps("convert " + path("none.pth") + " -o " + path(".")), 2, "is a directory");
  // A character device like /dev/null, where the file system lets this process make one.
  const std::string device = path("null");
  if (::mknod(device.c_str(), S_IFCHR | 0600, makedev(1, 3)) == 0) {
    expect_error(vkdps("convert " + path("none.pth") + " -o " + device), 2, "is a character device");
    EXPECT_TRUE(fs::is_character_file(fs::symlink_status(device)));
  }
  // Output folders: a regular file (or a FIFO) is refused before the scene is read.
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + file + " --method classic"), 2,
               file + ": exists and is a regular file, not a folder");
  expect_error(vkdps("reconstruct " + sample("mvs_test_00000") + " -o " + fifo + " --method classic"), 2,
               fifo + ": exists and is a FIFO, not a folder");
  EXPECT_TRUE(unchanged(file));
}

// A result that never reaches standard output (a full disk; /dev/full) is a failure naming
// the reason, not exit 0 with an empty file.
TEST_F(CliTest, ResultsThatCannotBeWrittenFail) {
  const size_t w = 8, h = 4;
  std::vector<float> depth(w * h, 2.0f);
  write_npy_f32(path("d.npy"), {h, w}, depth.data());
  auto to_full = [&](const std::string& args) {
    // stderr to the pipe, stdout to /dev/full.
    Result r;
    FILE* pipe = popen((std::string(VKDPS_CLI) + " " + args + " 2>&1 >/dev/full").c_str(), "r");
    if (!pipe) return r;
    char buffer[4096];
    size_t n;
    while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) r.output.append(buffer, n);
    const int status = pclose(pipe);
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::printf("$ vkdps %s >/dev/full\n%s(exit %d)\n", args.c_str(), r.output.c_str(), r.code);
    return r;
  };
  const std::string reason = "writing to standard output failed: No space left on device";
  expect_error(to_full("eval " + path("d.npy") + " " + path("d.npy") + " --json"), 1, reason);
  expect_error(to_full("eval " + path("d.npy") + " " + path("d.npy")), 1, reason);
  expect_error(to_full("devices"), 1, reason);
  // The same commands to a file that can take the result succeed.
  EXPECT_EQ(vkdps("eval " + path("d.npy") + " " + path("d.npy") + " --json").code, 0);
}

TEST_F(CliTest, BadArguments) {
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + path("out")), 2, "--weights");
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic --size 64"), 2,
               "--size");
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --weights " + path("missing.vkdpsw")),
               2, "missing.vkdpsw");
  expect_error(vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic --size 100x100"), 2,
               "128x128");
}

// Injected faults (vk/fault_injection.hpp) become exit code 1 with a clear
// message, and leave no output behind.
TEST_F(CliTest, DeviceLostAndOutOfMemoryAreRuntimeFailures) {
  const std::string run =
      "run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic --size 160x128 --labels 8";
  expect_error(vkdps(run, "VKDPS_FAULT=device_lost"), 1, "DEVICE_LOST");
  EXPECT_FALSE(fs::exists(path("out/depth.npy")));
  expect_error(vkdps(run, "VKDPS_FAULT=device_alloc:3"), 1, "device memory exhausted");
  // The CLI, not the library, knows which of its flags make a forward smaller.
  expect_error(vkdps(run, "VKDPS_FAULT=device_alloc:3"), 1, "--size WIDTHxHEIGHT");
  expect_error(vkdps(run, "VKDPS_FAULT=host_alloc:2"), 1, "host memory exhausted");
  EXPECT_FALSE(fs::exists(path("out/depth.npy")));
}

TEST_F(CliTest, UnknownDeviceIsARuntimeFailure) {
  expect_error(
      vkdps("run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic --device no-such-gpu"), 1,
      "no-such-gpu");
}

// ---------------------------------------------------------------- reconstruct

// Five consecutive views of a real HoloLens sequence, reduced in size so the suite stays quick.
constexpr const char* kSequence = "hololens_seq_5";
constexpr const char* kSmall = " --size 270x180 --labels 32";
const char* const kSequenceStems[] = {"00150", "00152", "00154", "00156", "00158"};

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// make-weights: the same seed gives the same file (the suite's random weights
// are made this way), another seed another; the file loads as DPSNet weights;
// --help is help, and an output that is a folder is refused.
TEST_F(CliTest, MakeWeightsWritesRandomWeightsThatLoad) {
  const Result help = vkdps("make-weights --help");
  EXPECT_EQ(help.code, 0);
  EXPECT_NE(help.output.find("useless for depth"), std::string::npos) << help.output;
  ASSERT_EQ(vkdps("make-weights --random " + path("a.vkdpsw")).code, 0);
  ASSERT_EQ(vkdps("make-weights --random " + path("b.vkdpsw")).code, 0);
  ASSERT_EQ(vkdps("make-weights --random " + path("c.vkdpsw") + " --seed 12").code, 0);
  EXPECT_EQ(read_bytes(path("a.vkdpsw")), read_bytes(path("b.vkdpsw")));
  EXPECT_NE(read_bytes(path("a.vkdpsw")), read_bytes(path("c.vkdpsw")));
  EXPECT_NO_THROW(Weights::load(path("c.vkdpsw")));
  fs::create_directories(path("folder"));
  expect_error(vkdps("make-weights --random " + path("folder")), 2, "folder");
}

// Every regular file under `dir`, relative.
std::vector<std::string> files_under(const fs::path& dir) {
  std::vector<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(fs::relative(e.path(), dir).string());
  std::sort(files.begin(), files.end());
  return files;
}

TEST_F(CliTest, ReconstructClassicSequence) {
  const std::string out = path("out");
  auto r = vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method classic" + kSmall);
  ASSERT_EQ(r.code, 0);
  for (const char* fragment : {"neighbours from the poses", "pairs (", "[5/5] 00158.png", "ETA", "5 view(s) done",
                               "0 skipped", "fused ", "5 image(s) decoded"})
    EXPECT_NE(r.output.find(fragment), std::string::npos) << fragment;
  const auto pairs = recon::read_pairs(out + "/pairs.txt", 5);
  ASSERT_EQ(pairs.size(), 5u);
  for (const auto& e : pairs) EXPECT_GE(e.neighbours.size(), 2u) << "view " << e.reference;
  for (const char* stem : kSequenceStems) {
    const std::string depth = out + "/depth/" + stem + ".npy";
    const auto d = io::read_depth(depth);
    EXPECT_EQ(d.width, 270);
    EXPECT_EQ(d.height, 180);
    EXPECT_EQ(io::read_depth(out + "/depth/" + stem + ".png").values.size(), d.values.size());
    EXPECT_FALSE(cv::imread(out + "/depth/" + stem + "_color.png").empty());
    check_confidence(out + "/confidence/" + stem, depth);
    const cv::Mat mask = cv::imread(out + "/masks/" + stem + ".png", cv::IMREAD_UNCHANGED);
    ASSERT_EQ(mask.type(), CV_8UC1);
    EXPECT_GT(cv::countNonZero(mask), 270 * 180 / 10) << stem;
    EXPECT_TRUE(fs::is_regular_file(out + "/colmap/stereo/depth_maps/" + stem + ".png.geometric.bin"));
    EXPECT_TRUE(fs::is_regular_file(out + "/colmap/stereo/normal_maps/" + stem + ".png.geometric.bin"));
    EXPECT_TRUE(fs::is_regular_file(out + "/colmap/images/" + stem + ".png"));
  }
  const auto points = recon::read_fused_ply(out + "/fused.ply");
  EXPECT_GT(points.size(), 20000u);
  EXPECT_NE(r.output.find("fused " + std::to_string(points.size()) + " points"), std::string::npos);

  // The filter keeps the better pixels, and the fused cloud lies near the ground truth.
  auto e = vkdps("eval-scene " + out + " " + sample(kSequence) + " --json");
  ASSERT_EQ(e.code, 0);
  // Another scene with the same image names is not the one reconstructed.
  expect_error(vkdps("eval-scene " + out + " " + copy_scene(kSequence)), 2,
               "was reconstructed from " + fs::absolute(sample(kSequence)).lexically_normal().string());
  const auto j = nlohmann::json::parse(e.output.substr(e.output.find('{')));
  EXPECT_EQ(j.at("views"), 5);
  // Pinned near what lavapipe measures (2026-12-15): mean a1 0.8296, kept a1
  // 0.8737 of 61% of the pixels, accuracy 0.328, F-score 0.246. With the view
  // selection's 5 deg peak instead of 3 deg: a1 0.8167, F-score 0.220.
  EXPECT_GT(j.at("mean_a1").get<double>(), 0.825);
  EXPECT_GT(j.at("kept_a1").get<double>(), j.at("mean_a1").get<double>());
  EXPECT_GT(j.at("kept_a1").get<double>(), 0.865);
  EXPECT_GT(j.at("kept_share").get<double>(), 0.55);
  // 270 x 180 with 32 labels is coarse: hololens_seq_100 at full size does much better (README).
  EXPECT_GT(j.at("accuracy").get<double>(), 0.30);
  EXPECT_GT(j.at("f_score").get<double>(), 0.235);
  // The per-view abs_rel split by how many of a view's sources see each pixel: the parts add up,
  // and the fewer sources see a pixel, the worse its depth. Measured here (2026-12-21): 22% of
  // the pixels seen by none at abs_rel 0.317, 42% by one at 0.123, 36% by both at 0.106 (the
  // sample's poses and sensor depth disagree by centimetres, which the 1% test sees).
  const auto groups = j.at("by_visibility");
  ASSERT_EQ(groups.size(), 3u);
  double share = 0, contribution = 0;
  for (const auto& g : groups) share += g.at("share").get<double>(), contribution += g.at("contribution").get<double>();
  EXPECT_NEAR(share, 1.0, 1e-9);
  EXPECT_NEAR(contribution, j.at("mean_abs_rel").get<double>(), 1e-9);
  EXPECT_GT(groups[2].at("share").get<double>(), 0.25);
  EXPECT_LT(groups[0].at("share").get<double>(), 0.35);
  EXPECT_GT(groups[0].at("abs_rel").get<double>(), 2 * groups[1].at("abs_rel").get<double>());
  EXPECT_GT(groups[1].at("abs_rel").get<double>(), groups[2].at("abs_rel").get<double>());

  // The kept pixels by ground-truth depth range, and the error maps, recomputed
  // here from the files eval-scene reads (ground truth resized to the depth
  // map's size by nearest neighbour).
  {
    auto m = vkdps("eval-scene " + out + " " + sample(kSequence) + " --json --error-maps " + path("errors"));
    ASSERT_EQ(m.code, 0);
    const auto report = nlohmann::json::parse(m.output.substr(m.output.find('{')));
    const auto ranges = report.at("kept_by_depth");
    const std::vector<double> edges = {0.5, 1, 1.5, 2, 3, 5, 10};
    std::vector<std::vector<float>> relative(edges.size() - 1);
    std::vector<size_t> within(edges.size() - 1);
    size_t too_far = 0, too_near = 0, no_truth = 0;
    for (const char* stem : kSequenceStems) {
      const auto pred = io::read_depth(out + "/depth/" + stem + ".npy");
      auto truth = io::read_depth(sample(kSequence) + "/depth/" + stem + ".png");
      cv::Mat g(truth.height, truth.width, CV_32F, truth.values.data()), g_small;
      cv::resize(g, g_small, cv::Size(pred.width, pred.height), 0, 0, cv::INTER_NEAREST);
      const cv::Mat mask = cv::imread(out + "/masks/" + stem + ".png", cv::IMREAD_UNCHANGED);
      const cv::Mat map = cv::imread(path("errors/") + stem + ".png", cv::IMREAD_UNCHANGED);
      ASSERT_EQ(map.type(), CV_8UC3) << stem;
      ASSERT_EQ(map.size(), mask.size()) << stem;
      std::vector<float> view_errors;
      for (int i = 0; i < pred.width * pred.height; ++i) {
        const double gt = g_small.at<float>(i / pred.width, i % pred.width), p = pred.values[i];
        const cv::Vec3b bgr = map.at<cv::Vec3b>(i / pred.width, i % pred.width);
        if (!(gt >= 0.5 && gt <= 10)) {
          no_truth += bgr == cv::Vec3b(80, 80, 80);
          continue;
        }
        const bool kept = mask.data[i] != 0;
        if (kept && p > 1.1 * gt) too_far += bgr == cv::Vec3b(0, 0, 255);
        if (kept && p > 0 && p < 0.9 * gt) too_near += bgr == cv::Vec3b(255, 0, 0);
        if (!kept) {
          EXPECT_LE(std::max(bgr[0], bgr[2]), 128) << stem << " pixel " << i << ": dropped, so dim";
          continue;
        }
        const size_t r = std::min<size_t>(std::upper_bound(edges.begin(), edges.end(), gt) - edges.begin() - 1, 5);
        relative[r].push_back(static_cast<float>((p - gt) / gt));
        view_errors.push_back(relative[r].back());
        within[r] += std::abs(p - gt) < 0.05;
      }
      std::sort(view_errors.begin(), view_errors.end());
      ASSERT_FALSE(view_errors.empty());
      EXPECT_EQ(report.at("view_median_relative_error").at(std::string(stem) + ".png").get<double>(),
                view_errors[(view_errors.size() - 1) / 2])
          << stem;
    }
    EXPECT_GT(too_far, 100u);
    EXPECT_GT(too_near, 100u);
    EXPECT_GT(no_truth, 1000u);
    size_t listed = 0;
    for (size_t r = 0; r < relative.size(); ++r) {
      if (relative[r].empty()) continue;
      ASSERT_LT(listed, ranges.size());
      const auto& range = ranges[listed++];
      EXPECT_EQ(range.at("min_depth").get<double>(), edges[r]);
      EXPECT_EQ(range.at("pixels").get<size_t>(), relative[r].size());
      EXPECT_DOUBLE_EQ(range.at("within_threshold").get<double>(), static_cast<double>(within[r]) / relative[r].size());
      auto& v = relative[r];
      std::sort(v.begin(), v.end());
      EXPECT_EQ(range.at("median_relative_error").get<double>(), v[(v.size() - 1) / 2]) << edges[r];
    }
    EXPECT_EQ(listed, ranges.size());
    EXPECT_GE(listed, 2u);
  }

  // vkdps fuse reads the maps view by view and streams the cloud: the same
  // points, in the same order, as fusing all maps held in memory at once.
  {
    const io::Scene scene = io::load_scene(sample(kSequence));
    const auto pairs_list = recon::read_pairs(out + "/pairs.txt", 5);
    std::vector<recon::FusionView> views(5);
    for (size_t i = 0; i < 5; ++i) {
      const auto& sv = scene.views[i];
      auto& v = views[i];
      v.name = sv.name;
      const auto depth = io::read_depth(out + "/depth/" + kSequenceStems[i] + ".npy");
      v.width = depth.width;
      v.height = depth.height;
      v.depth = depth.values;
      v.confidence = io::read_depth(out + "/confidence/" + kSequenceStems[i] + ".npy").values;
      v.rgb.assign(3 * v.depth.size(), 0);
      v.K = resized_intrinsics(sv.K, sv.width, sv.height, 270, 180);
      v.pose = sv.pose;
      for (const auto& n : pairs_list[i].neighbours) v.neighbours.push_back(n.view);
    }
    // The same fusion in memory, then the same outlier removal.
    const auto fused = recon::fuse(views, {});
    std::vector<float> xyz;
    for (const auto& p : fused.points) xyz.insert(xyz.end(), {p.x, p.y, p.z});
    const recon::FusionOptions defaults;
    const std::vector<uint8_t> kept =
        recon::statistical_inliers(xyz, defaults.outlier_neighbours, defaults.outlier_std_ratio);
    std::vector<recon::FusedPoint> in_memory;
    for (size_t i = 0; i < fused.points.size(); ++i)
      if (kept[i]) in_memory.push_back(fused.points[i]);
    ASSERT_EQ(in_memory.size(), points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      const auto &a = points[i], &b = in_memory[i];
      ASSERT_TRUE(a.x == b.x && a.y == b.y && a.z == b.z && a.nx == b.nx && a.ny == b.ny && a.nz == b.nz) << i;
    }
  }

  // A rerun finds every view complete and computes nothing.
  const auto before = fs::last_write_time(out + "/depth/00154.npy");
  r = vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method classic" + kSmall);
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("5 view(s) already complete"), std::string::npos);
  EXPECT_EQ(r.output.find("device "), std::string::npos) << "no view to compute: no device needed";
  EXPECT_EQ(fs::last_write_time(out + "/depth/00154.npy"), before);

  // A damaged view (a depth map cut short, a PNG without its end) is not
  // complete: fuse names it, and a rerun recomputes only it.
  const std::string depth = file_text(out + "/depth/00154.npy");
  fs::resize_file(out + "/depth/00154.npy", 1000);
  const std::string colour = out + "/depth/00156_color.png";
  fs::resize_file(colour, fs::file_size(colour) - 100);
  expect_error(vkdps("fuse " + out), 2, "view 00154.png has no complete depth and confidence maps");
  r = vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method classic" + kSmall);
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("view 00154.png: " + out + "/depth/00154.npy: truncated"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("00156_color.png is cut short (no IEND chunk); recomputing it"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("3 view(s) already complete"), std::string::npos) << r.output;
  EXPECT_EQ(file_text(out + "/depth/00154.npy"), depth);
  // Other settings into the same folder are refused rather than mixed in.
  expect_error(vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method classic --size 270x180"), 2,
               "other settings");
}

// Shards 1/2 and 2/2 then `vkdps fuse` write what one run writes, byte for
// byte, with DPSNet (random weights).
TEST_F(CliTest, ReconstructShardsEqualOneRunWithDpsnet) {
  WeightsFile::save(path("random.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  const std::string args = " --weights " + path("random.vkdpsw") +
                           " --size 192x128 --labels 16 --views 00150.png "
                           "00152.png 00154.png --quiet";
  auto one = vkdps("reconstruct " + sample(kSequence) + " -o " + path("one") + args);
  ASSERT_EQ(one.code, 0);
  // Three views with two sources each: 9 images' features, of which the images
  // that serve twice come from the cache.
  EXPECT_NE(one.output.find("DPSNet features: 4 computed, 5 reused from the cache"), std::string::npos) << one.output;
  auto r = vkdps("reconstruct " + sample(kSequence) + " -o " + path("sharded") + args + " --shard 1/2");
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("run: vkdps fuse"), std::string::npos);
  EXPECT_FALSE(fs::exists(path("sharded/fused.ply")));
  expect_error(vkdps("fuse " + path("sharded")), 2, "00152.png has no complete depth");
  EXPECT_TRUE(fs::exists(path("sharded/depth/00150.npy")));
  ASSERT_EQ(vkdps("reconstruct " + sample(kSequence) + " -o " + path("sharded") + args + " --shard 2/2").code, 0);
  ASSERT_EQ(vkdps("fuse " + path("sharded")).code, 0);
  const auto files = files_under(path("one"));
  EXPECT_EQ(files, files_under(path("sharded")));
  EXPECT_GT(files.size(), 15u);
  for (const auto& f : files) EXPECT_EQ(read_bytes(path("one/" + f)), read_bytes(path("sharded/" + f))) << f;
  // Without the feature cache every image's features are computed for every
  // view that uses it: the same bytes.
  r = vkdps("reconstruct " + sample(kSequence) + " -o " + path("uncached") + args + " --no-feature-cache");
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("DPSNet features: 9 computed, 0 reused"), std::string::npos) << r.output;
  EXPECT_EQ(files, files_under(path("uncached")));
  for (const auto& f : files) EXPECT_EQ(read_bytes(path("one/" + f)), read_bytes(path("uncached/" + f))) << f;
  // Random weights: any confidence in [0, 1] will do.
  check_confidence(path("one/confidence/00152"), path("one/depth/00152.npy"), 0.0f);
  // --outlier-neighbours 0 turns the outlier removal off; the options are checked like the others.
  r = vkdps("fuse " + path("sharded") + " --outlier-neighbours 0");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("points (0 outliers removed)"), std::string::npos) << r.output;
  for (const auto& [option, message] :
       {std::pair<std::string, std::string>{" --outlier-neighbours 65", "'65' is not a whole number in [0, 64]"},
        {" --outlier-std-ratio 0", "'0' is not a number in (0, 1e+30]"}}) {
    r = vkdps("fuse " + path("sharded") + option);
    EXPECT_EQ(r.code, 2) << option;
    EXPECT_NE(r.output.find(message), std::string::npos) << r.output;
  }
}

// ---- Issue 43, hostile input third round: reconstruct, fuse and eval-scene.

// A copy of the two-view DeMoN sample with its second image renamed to `name`
// (the first is 0000.jpg; file name order keeps the poses' order for names after it).
std::string demon_pair_named(const fs::path& dir, const std::string& name) {
  const fs::path to = dir / ("pair_" + std::to_string(std::hash<std::string>{}(name)));
  fs::copy(source_dir() / "samples" / "mvs_test_00000", to, fs::copy_options::recursive);
  for (auto& entry : fs::recursive_directory_iterator(to))
    fs::permissions(entry.path(), fs::perms::owner_write, fs::perm_options::add);
  fs::rename(to / "0001.jpg", to / name);
  return to.string();
}

constexpr const char* kTiny = " --method classic --size 160x128 --labels 8";

// v.png's colour preview is depth/v_color.png, v_color.png's depth PNG too; a.jpg
// and a.png share every map: refused before the device, naming both and the fix.
TEST_F(CliTest, ReconstructRefusesViewsWhoseOutputsCollide) {
  for (const std::string name : {"0000_color.jpg", "0000.png"}) {
    const Result r = vkdps("reconstruct " + demon_pair_named(dir_, name) + " -o " + path("out") + kTiny);
    expect_error(r, 2, "images 0000.jpg and " + name);
    EXPECT_NE(r.output.find("rename one of them"), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("device "), std::string::npos);
    EXPECT_FALSE(fs::exists(path("out")));
  }
}

// Names that reconstruct.json (JSON: UTF-8) or the file system (NAME_MAX, with
// the ".NAME.vkdps-tmp" of a temporary) cannot carry: refused before the device.
TEST_F(CliTest, ReconstructRefusesNamesItsOutputsCannotCarry) {
  Result r = vkdps("reconstruct " + demon_pair_named(dir_, "caf\xe9.jpg") + " -o " + path("out") + kTiny);
  expect_error(r, 2, "the image name caf\\xe9.jpg is not valid UTF-8");
  EXPECT_EQ(r.output.find("device "), std::string::npos);
  const std::string long_name = "1" + std::string(236, 'x') + ".jpg";  // 241 bytes: its _color.png is 247
  r = vkdps("reconstruct " + demon_pair_named(dir_, long_name) + " -o " + path("out") + kTiny);
  expect_error(r, 2, "of 247 bytes, and with the 11 bytes its temporary adds longer than the 255 bytes");
  EXPECT_EQ(r.output.find("device "), std::string::npos);
  EXPECT_FALSE(fs::exists(path("out")));
}

// The output folder is the scene, inside it or holds it (also through a
// symbolic link and ".."): refused before any work, the scene untouched.
TEST_F(CliTest, ReconstructOutputFolderStaysApartFromTheScene) {
  const std::string scene = copy_scene(kSequence);
  const auto before = files_under(scene);
  fs::create_symlink(scene, path("link"));
  for (const std::string& out : {scene, scene + "/depth", scene + "/sub/out", path("link") + "/x",
                                 scene + "/../" + fs::path(scene).filename().string(), dir_.string()}) {
    const Result r = vkdps("reconstruct " + scene + " -o " + out + kTiny);
    expect_error(r, 2, "the output folder " + out);
    EXPECT_NE(r.output.find("choose a folder outside it"), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("device "), std::string::npos);
  }
  // An output's folder that is a symbolic link into the scene.
  fs::create_directories(path("linked"));
  fs::create_symlink(scene + "/depth", path("linked/depth"));
  expect_error(vkdps("reconstruct " + scene + " -o " + path("linked") + kTiny), 2,
               "the output folder " + path("linked") + "/depth is or lies inside the scene");
  EXPECT_EQ(files_under(scene), before);
}

// A COLMAP image named with an extension OpenCV cannot write (PNG data) is
// written into the workspace as PNG under its name (it failed in imencode
// after every view); --error-maps into the scene or the reconstruction's
// folders is refused before anything is written.
TEST_F(CliTest, UnusualImageExtensionsAndErrorMapsBesideTheirInputs) {
  const std::string scene = copy_scene(kSequence);
  fs::rename(scene + "/images/00154.png", scene + "/images/00154.image");
  std::string images = read_bytes(scene + "/sparse/images.txt");
  images.replace(images.find("00154.png"), 9, "00154.image");
  write_text(scene + "/sparse/images.txt", images);
  const std::string out = path("out");
  ASSERT_EQ(vkdps("reconstruct " + scene + " -o " + out + kTiny + " --quiet").code, 0);
  EXPECT_EQ(read_bytes(out + "/colmap/images/00154.image").substr(0, 4), "\x89PNG");

  const std::string truth = read_bytes(scene + "/depth/00154.png");
  for (const std::string& maps : {scene + "/depth", scene, out + "/depth", out, dir_.string()}) {
    const Result r = vkdps("eval-scene " + out + " " + scene + " --error-maps " + maps);
    expect_error(r, 2, "--error-maps " + maps);
  }
  EXPECT_EQ(read_bytes(scene + "/depth/00154.png"), truth);
  ASSERT_EQ(vkdps("eval-scene " + out + " " + scene + " --error-maps " + out + "/errors").code, 0);
  EXPECT_TRUE(fs::is_regular_file(out + "/errors/00154.png"));

  // A depth map that declares a huge shape (a sparse file of 80 GB) is refused
  // by its size, not allocated; a recorded scale past 1e30 is refused.
  {
    std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (128, 160000000), }";
    header += std::string(117 - header.size(), ' ') + "\n";
    std::ofstream npy(out + "/depth/00152.npy", std::ios::binary | std::ios::trunc);
    npy << "\x93NUMPY\x01" << '\0' << static_cast<char>(header.size()) << '\0' << header;
  }
  fs::resize_file(out + "/depth/00152.npy", 128 + uint64_t{4} * 128 * 160000000);
  expect_error(vkdps("fuse " + out), 2, "00152.npy is larger than a 160x128 float32 map");
  expect_error(vkdps("eval-scene " + out + " " + scene), 2, "00152.npy: 81920000128 bytes, more than a float32 map");
  fs::remove(out + "/depth/00152.npy");
  std::string manifest = read_bytes(out + "/reconstruct.json");
  manifest.replace(manifest.find("\"scale\": 0.0"), 12, "\"scale\": 1e308");
  write_text(out + "/reconstruct.json", manifest);
  expect_error(vkdps("fuse " + out), 2, "reconstruct.json: scale 1e+308 is not a number from 0 to 1e30");
}

// Sparse points with absurd coordinates are named (file and line), not a run
// whose every view finds no usable neighbour.
TEST_F(CliTest, AbsurdSparsePointsAreNamed) {
  const std::string scene = copy_scene(kSequence);
  std::string points = "# points\n";
  for (int i = 1; i <= 40; ++i)
    points += std::to_string(i) + " " + (i == 7 ? "1e39" : "0.1") + " 0.2 " + std::to_string(1 + i * 0.01) +
              " 0 0 0 0.5 26 0 27 0\n";
  write_text(scene + "/sparse/points3D.txt", points);
  const Result r = vkdps("reconstruct " + scene + " -o " + path("out") + kTiny);
  expect_error(r, 2, "points3D.txt:8: coordinate '1e39' is beyond 1e9");
  EXPECT_EQ(r.output.find("device "), std::string::npos);
}

// JSON nested 32 Mi deep or 32 Mi values wide as OUT/reconstruct.json, and a
// 63 MiB --pairs for a five-view scene, are refused within the memory budget
// (they took 2.5, 1.1 and 1.3 GiB).
TEST_F(CliTest, HostileManifestsAndPairFilesStayBounded) {
  fs::create_directories(path("deep"));
  fs::create_directories(path("wide"));
  {
    std::ofstream deep(path("deep/reconstruct.json"), std::ios::binary);
    deep << std::string(size_t{32} << 20, '[');
    std::ofstream wide(path("wide/reconstruct.json"), std::ios::binary);
    wide << '[';
    const std::string zeros = [] {
      std::string text;
      for (int i = 0; i < (1 << 19); ++i) text += "0,";
      return text;
    }();
    for (int i = 0; i < 63; ++i) wide << zeros;
    wide << "0]";
    std::ofstream pairs(path("pairs.txt"), std::ios::binary);
    const std::string line = "0 1 0.5 2 0.5 3 0.5\n";
    for (int i = 0; i < (63 << 20) / 20; ++i) pairs << line;
  }
  Measured m = vkdps_measured("fuse " + path("deep"));
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("reconstruct.json: nested deeper than 8 levels"), std::string::npos);
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  m = vkdps_measured("fuse " + path("wide"));
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("reconstruct.json: more than 4194304 JSON values"), std::string::npos);
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  m = vkdps_measured("reconstruct " + sample(kSequence) + " -o " + path("out") + kTiny + " --pairs " +
                     path("pairs.txt"));
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("bytes a pair file of a scene of 5 views may have"), std::string::npos);
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
}

// Photos to depth the way users have them (issue 24): COLMAP's structure from
// motion (scripts/colmap_sfm.sh, the camera's intrinsics known) on the five
// sample photos, their poses ignored; then reconstruct with no depth option,
// so the sweep comes from the model's sparse points in its arbitrary units.
// Against the ground truth after one median scale a view: measured a1 0.55,
// 0.84, 0.87, 0.63, 0.87 (three runs alike), against 0.63, 0.87, 0.88, 0.90,
// 0.82 with the sample's own poses; and one scale for the whole model (the
// views' scales within 8% of each other).
TEST_F(CliTest, PhotosToDepthThroughColmap) {
  if (std::system("command -v colmap > /dev/null 2>&1") != 0) GTEST_SKIP() << "colmap is not installed";
  const std::string sfm = path("sfm");
  const std::string command = "bash " + source_dir().string() +
                              "/scripts/colmap_sfm.sh --camera-model PINHOLE --camera-params "
                              "495.567757,495.481963,269.502897,169.194112 " +
                              sample(kSequence) + "/images " + sfm + " > " + path("sfm.log") + " 2>&1";
  const int status = std::system(command.c_str());
  const std::string log = read_bytes(path("sfm.log"));
  std::printf("%s", log.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_NE(log.find("5 of 5 images registered"), std::string::npos);
  const Result r = vkdps("reconstruct " + sfm + "/scene -o " + path("out") + " --method classic");
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("depth planes per view from the sparse points of 5 of 5 views"), std::string::npos);
  EXPECT_NE(r.output.find("(model units)"), std::string::npos);
  double a1 = 0, lowest_scale = 1e30, highest_scale = 0;
  for (const char* stem : kSequenceStems) {
    const Result e = vkdps("eval " + path("out/depth/") + stem + ".npy " + sample(kSequence) + "/depth/" + stem +
                           ".png --align median --json");
    ASSERT_EQ(e.code, 0);
    const io::DepthMetrics m = parse_metrics(e.output);
    a1 += m.a1 / 5;
    lowest_scale = std::min(lowest_scale, m.scale);
    highest_scale = std::max(highest_scale, m.scale);
  }
  EXPECT_GT(a1, 0.70);
  EXPECT_LT(highest_scale / lowest_scale, 1.15);
}

// Debian's colmap (3.8) reads the dense workspace and fuses it.
TEST_F(CliTest, ColmapStereoFusionReadsTheWorkspace) {
  if (std::system("command -v colmap > /dev/null 2>&1") != 0) GTEST_SKIP() << "colmap is not installed";
  const std::string out = path("out");
  ASSERT_EQ(vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method classic --quiet" + kSmall).code, 0);
  const std::string ply = out + "/colmap/fused.ply";
  const std::string command = "QT_QPA_PLATFORM=offscreen colmap stereo_fusion --workspace_path " + out +
                              "/colmap --workspace_format COLMAP --input_type geometric --output_path " + ply + " > " +
                              path("colmap.log") + " 2>&1";
  const int status = std::system(command.c_str());
  std::printf("%s", read_bytes(path("colmap.log")).c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  std::ifstream in(ply, std::ios::binary);
  std::string line;
  size_t vertices = 0;
  while (std::getline(in, line) && line != "end_header")
    if (line.rfind("element vertex ", 0) == 0) vertices = std::stoul(line.substr(15));
  // COLMAP's defaults (5 pixels agreeing within 1% in depth) are strict for
  // 270 x 180 with 32 labels: 1301 points with the sources the 5-deg view
  // selection chose, 266 with the 3-deg one's (the adjacent views). The floor
  // catches a workspace COLMAP reads but finds no overlap in (no sparse points).
  EXPECT_GT(vertices, 200u) << "colmap fused (almost) no points from the workspace";
}

// PatchMatch through the CLI: depth, confidence and unit normals, 0 where the depth is invalid.
TEST_F(CliTest, PatchMatchRunWritesDepthAndNormals) {
  auto r = vkdps("run " + sample("hololens_00142") + " -o " + path("out") + " --method patchmatch --ref 00142.png");
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* fragment : {"depth range", "(continuous)", "normal.npy", "photometric"})
    EXPECT_NE(r.output.find(fragment), std::string::npos) << fragment;
#if defined(__x86_64__)
  // lavapipe runs the weights-free methods at 256 bits, where they are fastest (vk/lavapipe_settings.hpp).
  const char* width = std::getenv("LP_NATIVE_VECTOR_WIDTH");
  if (r.output.find("llvmpipe") != std::string::npos && __builtin_cpu_supports("avx512f") &&
      (width == nullptr || width[0] == '\0')) {
    EXPECT_NE(r.output.find("256 bits"), std::string::npos) << r.output;
  }
#endif
  check_outputs(path("out"), "depth", 540, 360);
  check_confidence(path("out/confidence"), path("out/depth.npy"));
  const NpyArray normals = read_npy(path("out/normal.npy"));
  ASSERT_EQ(normals.shape, (std::vector<size_t>{3, 360, 540}));
  const std::vector<float> n = npy_as_float(normals);
  const auto depth = io::read_depth(path("out/depth.npy"));
  const size_t plane = 540 * 360;
  size_t valid = 0;
  for (size_t i = 0; i < plane; ++i) {
    const float length = std::sqrt(n[i] * n[i] + n[plane + i] * n[plane + i] + n[2 * plane + i] * n[2 * plane + i]);
    if (depth.values[i] > 0) {
      ++valid;
      ASSERT_NEAR(length, 1.0f, 1e-4f) << i;
    } else {
      ASSERT_EQ(length, 0.0f) << i;
    }
  }
  EXPECT_GT(valid, plane * 6 / 10);
  auto e = vkdps("eval " + path("out/depth.npy") + " " + sample("hololens_00142/depth/00142.png") + " --json");
  ASSERT_EQ(e.code, 0);
  const auto m = parse_metrics(e.output);
  std::printf("[quality] patchmatch on hololens_00142: abs_rel %.4f a1 %.4f\n", m.abs_rel, m.a1);
  EXPECT_GE(m.a1, 0.0);
}

// reconstruct --method patchmatch: the photometric pass of every view, then each view's
// geometric pass; normals in normal/ and in the COLMAP workspace; a rerun recomputes nothing.
TEST_F(CliTest, ReconstructPatchMatchSequence) {
  const std::string out = path("out");
  auto r = vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method patchmatch" + kSmall);
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* fragment : {"[photometric 5/5]", "[5/5] 00158.png", "5 view(s) done", "fused "})
    EXPECT_NE(r.output.find(fragment), std::string::npos) << fragment;
  for (const char* stem : kSequenceStems) {
    const NpyArray photometric = read_npy(out + "/patchmatch/" + stem + ".npy");
    EXPECT_EQ(photometric.shape, (std::vector<size_t>{4, 180, 270})) << stem;
    const auto normals = npy_as_float(read_npy(out + "/normal/" + stem + ".npy"));
    ASSERT_EQ(normals.size(), 3u * 270 * 180);
    // COLMAP's normal map holds unit normals where the fusion kept the pixel
    // (fitted to the kept depth around it: Fusion.NormalsFitTheSurfaceThroughNoiseAndKeepEdges).
    const std::string colmap = read_bytes(out + "/colmap/stereo/normal_maps/" + stem + ".png.geometric.bin");
    const std::string header = "270&180&3&";
    ASSERT_EQ(colmap.substr(0, header.size()), header);
    ASSERT_EQ(colmap.size(), header.size() + normals.size() * 4);
    std::vector<float> written(normals.size());
    std::memcpy(written.data(), colmap.data() + header.size(), colmap.size() - header.size());
    const size_t plane = normals.size() / 3;
    size_t nonzero = 0;
    for (size_t i = 0; i < plane; ++i) {
      const float n[3] = {written[i], written[plane + i], written[2 * plane + i]};
      const float norm = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      if (norm == 0) continue;
      ++nonzero;
      ASSERT_NEAR(norm, 1.0f, 1e-4f) << stem << " pixel " << i;
    }
    EXPECT_GT(nonzero, plane / 10) << stem;
  }
  // Each view is a source of its neighbours in both passes: its texels come from the cache, and
  // without the cache every output is the same bytes.
  const size_t at = r.output.find("PatchMatch source images: ");
  ASSERT_NE(at, std::string::npos) << r.output;
  EXPECT_GT(std::stoul(r.output.substr(at + 26)), 0u) << r.output.substr(at);
  auto uncached = vkdps("reconstruct " + sample(kSequence) + " -o " + path("uncached") + " --method patchmatch" +
                        kSmall + " --no-feature-cache");
  ASSERT_EQ(uncached.code, 0) << uncached.output;
  EXPECT_NE(uncached.output.find("PatchMatch source images: 0 reused"), std::string::npos) << uncached.output;
  const auto files = files_under(out);
  EXPECT_EQ(files, files_under(path("uncached")));
  for (const auto& f : files) EXPECT_EQ(read_bytes(out + "/" + f), read_bytes(path("uncached/" + f))) << f;
  auto again = vkdps("reconstruct " + sample(kSequence) + " -o " + out + " --method patchmatch" + kSmall);
  ASSERT_EQ(again.code, 0) << again.output;
  EXPECT_EQ(again.output.find("[photometric"), std::string::npos) << "a rerun recomputed photometric maps";
  EXPECT_NE(again.output.find("5 view(s) already complete"), std::string::npos);
  EXPECT_EQ(
      vkdps("reconstruct " + sample(kSequence) + " -o " + path("nine") + " --method patchmatch --neighbours 9" + kSmall)
          .code,
      2);
}

TEST_F(CliTest, ReconstructSkipsAViewWithoutUsableNeighbour) {
  write_text(path("pairs.txt"), "2\n0\n0\n1\n1 2 1.0\n");
  auto r = vkdps("reconstruct " + sample(kSequence) + " -o " + path("out") + " --method classic --pairs " +
                 path("pairs.txt") + kSmall);
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("1 view(s) done, 1 skipped"), std::string::npos);
  EXPECT_NE(r.output.find("skipped 00150.png: no usable neighbour"), std::string::npos);
  EXPECT_TRUE(fs::exists(path("out/depth/00152.npy")));
  EXPECT_FALSE(fs::exists(path("out/depth/00150.npy")));
  EXPECT_EQ(recon::format_pairs(recon::read_pairs(path("out/pairs.txt"), 5)),
            recon::format_pairs(recon::read_pairs(path("pairs.txt"), 5)));
}

// A PNG that is only its signature, an IHDR declaring `width` x `height` and IEND:
// enough for the header check, never decoded.
std::string png_header_only(uint32_t width, uint32_t height) {
  auto be32 = [](uint32_t v) {
    return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8),
                       static_cast<char>(v)};
  };
  std::string png = "\x89PNG\r\n\x1a\n";
  png += be32(13) + "IHDR" + be32(width) + be32(height) + std::string("\x08\x02\x00\x00\x00", 5) + be32(0);
  return png + be32(0) + "IEND" + be32(0);
}

// Sizes that cannot run are refused from the image headers and the device's
// limits, before any image is decoded and before anything is written: in
// about a second and a few hundred MiB, not after decoding every view
// (7.5-9.5 GB and bad_alloc before).
TEST_F(CliTest, ReconstructChecksSizesBeforeDecoding) {
  WeightsFile::save(path("random.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  Measured m = vkdps_measured("reconstruct " + sample(kSequence) + " -o " + path("out") + " --weights " +
                              path("random.vkdpsw") + " --size 8192x8192 -q");
  EXPECT_EQ(m.result.code, 1);
  EXPECT_NE(m.result.output.find("view 00150.png: a 8192x8192 forward with 64 labels"), std::string::npos)
      << m.result.output;
  EXPECT_LT(m.peak_rss_mib, kPeakRssWithPipelinesMib);
  EXPECT_FALSE(fs::exists(path("out"))) << "nothing is written for a run that cannot start";

  // Images declaring 16384 x 4096 (and a camera to match), at their own size.
  const std::string scene = copy_scene(kSequence);
  write_text(scene + "/sparse/cameras.txt", "1 PINHOLE 16384 4096 15000 15000 8191.5 2047.5\n");
  for (const auto& entry : fs::directory_iterator(scene + "/images"))
    std::ofstream(entry.path(), std::ios::binary) << png_header_only(16384, 4096);
  m = vkdps_measured("reconstruct " + scene + " -o " + path("out") + " --method classic -q");
  EXPECT_EQ(m.result.code, 1);
  EXPECT_NE(m.result.output.find("16384x4096 image is too large"), std::string::npos) << m.result.output;
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  EXPECT_FALSE(fs::exists(path("out")));
}

// Text inputs are regular files within a size and line cap: a FIFO is refused
// by name rather than blocking forever, a device rather than read to
// bad_alloc, and a points3D.txt without newlines at its line cap.
TEST_F(CliTest, TextInputsAreBoundedAndRegular) {
  const std::string base = " -o " + path("out") + " --method classic" + kSmall;
  ASSERT_EQ(::mkfifo(path("fifo").c_str(), 0600), 0);
  expect_error(vkdps("reconstruct " + sample(kSequence) + base + " --pairs " + path("fifo")), 2,
               path("fifo") + ": is a FIFO, not a regular file");
  expect_error(vkdps("reconstruct " + sample(kSequence) + base + " --pairs /dev/zero"), 2,
               "/dev/zero: is a character device, not a regular file");

  // fuse: reconstruct.json and pairs.txt a FIFO, a link to /dev/zero, damaged.
  fs::create_directories(path("fused"));
  fs::create_symlink(path("fifo"), path("fused/reconstruct.json"));
  expect_error(vkdps("fuse " + path("fused")), 2, "reconstruct.json: is a FIFO, not a regular file");
  fs::remove(path("fused/reconstruct.json"));
  fs::create_symlink("/dev/zero", path("fused/reconstruct.json"));
  expect_error(vkdps("fuse " + path("fused")), 2, "reconstruct.json: is a character device");
  fs::remove(path("fused/reconstruct.json"));
  write_text(path("fused/reconstruct.json"), "{\"scene\": 3}");
  expect_error(vkdps("fuse " + path("fused")), 2, "reconstruct.json: not a reconstruct.json written by vkdps");
  write_text(path("fused/reconstruct.json"), "{\"scene\": \"" + fs::absolute(sample(kSequence)).string() +
                                                 "\", \"width\": 0, \"height\": 0, \"views\": []}");
  fs::create_symlink(path("fifo"), path("fused/pairs.txt"));
  expect_error(vkdps("fuse " + path("fused")), 2, "pairs.txt: is a FIFO, not a regular file");

  // points3D.txt: 64 MiB without a newline, and one track line of 5 MiB.
  const std::string scene = copy_scene(kSequence);
  {
    std::ofstream points(scene + "/sparse/points3D.txt", std::ios::binary);
    const std::string chunk(1 << 20, '7');
    for (int i = 0; i < 64; ++i) points << chunk;
  }
  Measured m = vkdps_measured("reconstruct " + scene + base);
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("points3D.txt:1: line longer than 4194304 bytes"), std::string::npos)
      << m.result.output;
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  {
    std::ofstream points(scene + "/sparse/points3D.txt", std::ios::binary);
    points << "1 0 0 1 0 0 0 0.5";
    for (int i = 0; i < 700000; ++i) points << " 1 " << i;
    points << "\n";
  }
  m = vkdps_measured("reconstruct " + scene + base);
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("points3D.txt:1: line longer than"), std::string::npos) << m.result.output;
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  EXPECT_FALSE(fs::exists(path("out/depth")));
}

// Numbers outside an option's meaning, NaN included, are exit 2 naming the option.
TEST_F(CliTest, NumericOptionsRefuseNanAndOutOfRangeValues) {
  const std::pair<std::string, std::string> kCases[] = {
      {"fuse " + path("out") + " --max-depth-error nan", "--max-depth-error: 'nan' is not a number in (0, "},
      {"fuse " + path("out") + " --max-reprojection-error -1", "--max-reprojection-error: '-1' is not a number"},
      {"fuse " + path("out") + " --min-confidence 1.5", "--min-confidence: '1.5' is not a number in [0, 1]"},
      {"eval-scene " + path("out") + " " + sample(kSequence) + " --threshold -1", "--threshold: '-1' is not"},
      {"eval-scene " + path("out") + " " + sample(kSequence) + " --threshold nan", "--threshold: 'nan' is not"},
      {"run " + sample("hololens_00142") + " -o " + path("out") + " --method classic --min-depth 1e37",
       "--min-depth: '1e37' is not a number in (0, 10000]"},
      {"reconstruct " + sample(kSequence) + " -o " + path("out") + " --method classic --min-depth inf",
       "--min-depth: 'inf' is not"},
      {"eval a.npy b.npy --min-depth 5 --max-depth 1", "--min-depth 5 must be less than --max-depth 1"},
      {"eval a.npy b.npy --max-depth nan", "--max-depth: 'nan' is not"},
  };
  for (const auto& [args, message] : kCases) {
    const Result r = vkdps(args);
    EXPECT_EQ(r.code, 2) << args;
    EXPECT_NE(r.output.find(message), std::string::npos) << r.output;
  }
  EXPECT_FALSE(fs::exists(path("out")));
}

// A copy of the sequence sample with sparse points (from 00150.png's ground
// truth, seen by it and 00152.png), the translations and the points
// multiplied by `scale`.
std::string scaled_sequence(const fs::path& to, double scale) {
  fs::copy(source_dir() / "samples" / kSequence, to, fs::copy_options::recursive);
  const io::Scene scene = io::load_scene(to.string());
  const DepthMap truth = io::read_depth((to / "depth" / "00150.png").string());
  const io::SceneView& view = scene.views[0];
  const double sx = static_cast<double>(truth.width) / view.width, sy = static_cast<double>(truth.height) / view.height;
  std::string points = "# 3D point list\n";
  size_t id = 1;
  for (int y = 5; y < truth.height; y += 12)
    for (int x = 5; x < truth.width; x += 12) {
      const double z = truth.values[static_cast<size_t>(y) * truth.width + x];
      if (!(z > 0)) continue;
      // Camera to world: X = R^T (z K^-1 p - t).
      const double u = (x + 0.5) / sx - 0.5, v = (y + 0.5) / sy - 0.5;
      const double c[3] = {(u - view.K[2]) / view.K[0] * z, (v - view.K[5]) / view.K[4] * z, z};
      double w[3];
      for (int r = 0; r < 3; ++r) {
        w[r] = 0;
        for (int k = 0; k < 3; ++k) w[r] += view.pose[4 * k + r] * (c[k] - view.pose[4 * k + 3]);
      }
      char line[160];
      std::snprintf(line, sizeof line, "%zu %.17g %.17g %.17g 0 0 0 0.5 %llu 0 %llu 0\n", id++, w[0] * scale,
                    w[1] * scale, w[2] * scale, static_cast<unsigned long long>(scene.views[0].colmap_id),
                    static_cast<unsigned long long>(scene.views[1].colmap_id));
      points += line;
    }
  write_text((to / "sparse" / "points3D.txt").string(), points);
  // images.txt: TX TY TZ are fields 6-8 of every image line.
  std::ifstream in(to / "sparse" / "images.txt");
  std::string images, line;
  size_t data_lines = 0;  // an image line, then its POINTS2D line (empty or not)
  while (std::getline(in, line)) {
    if (!line.empty() && line[0] == '#') {
      images += line + "\n";
      continue;
    }
    if (data_lines++ % 2 == 0) {
      std::istringstream fields(line);
      std::vector<std::string> f{std::istream_iterator<std::string>(fields), std::istream_iterator<std::string>()};
      for (int k = 5; k < 8; ++k) {
        char value[40];
        std::snprintf(value, sizeof value, "%.17g", std::stod(f[k]) * scale);
        f[k] = value;
      }
      line.clear();
      for (const auto& field : f) line += (line.empty() ? "" : " ") + field;
    }
    images += line + "\n";
  }
  write_text((to / "sparse" / "images.txt").string(), images);
  return to.string();
}

// The sweep of a COLMAP model comes from its sparse points, so a model in any
// units gets the same depth map in its units: 0.05 and 20 times the sequence
// give 0.05 and 20 times its depth, classic and DPSNet, with no option. The
// default reference is the view that sees the most points, not the first
// registered, and its sources its best neighbours.
size_t count_of(const std::string& text, const std::string& part) {
  size_t count = 0;
  for (size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + part.size())) ++count;
  return count;
}

TEST_F(CliTest, SweepFromSparsePointsFollowsTheModelsScale) {
  WeightsFile::save(path("random.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  for (const std::string& method : {std::string(" --method classic"), " --weights " + path("random.vkdpsw")}) {
    std::vector<float> metric;
    for (const double scale : {1.0, 0.05, 20.0}) {
      const std::string scene = scaled_sequence(dir_ / ("scene_" + std::to_string(scale)), scale);
      const std::string out = path("out_" + std::to_string(scale));
      const Result r = vkdps("run " + scene + " -o " + out + method + " --size 192x128 --labels 32");
      ASSERT_EQ(r.code, 0) << r.output;
      EXPECT_NE(r.output.find("(model units) plus infinity, from 833 sparse points of 00150.png"), std::string::npos)
          << r.output;
      // 00150.png and 00152.png see all 833 points: the first by name is the
      // reference, and the only view sharing points with it its source.
      EXPECT_NE(r.output.find("reference 00150.png (the view that sees the most sparse points, 833), its best "
                              "neighbour as the source, sources 00152.png, 192x128"),
                std::string::npos)
          << r.output;
      // No warning about the sweep; at 20 units per metre depth.png cannot hold the depth
      // (65.535 units at most), and says so.
      const std::string png_warning = "pixels lie beyond the 65.535 units a 16-bit PNG";
      const size_t warnings = count_of(r.output, "warning"), png_warnings = count_of(r.output, png_warning);
      EXPECT_EQ(png_warnings, scale == 20.0 ? 1u : 0u) << r.output;
      EXPECT_EQ(warnings, png_warnings) << r.output;
      fs::remove_all(scene);
      const DepthMap depth = io::read_depth(out + "/depth.npy");
      if (scale == 1.0) {
        metric = depth.values;
        continue;
      }
      // Float rounding differs with the scale; where it tips a plane choice
      // the depth moves by less than a plane's spacing.
      size_t close = 0, within_5 = 0, valid = 0;
      for (size_t i = 0; i < metric.size(); ++i) {
        if (metric[i] <= 0) continue;
        ++valid;
        const double error = std::fabs(depth.values[i] / (scale * metric[i]) - 1);
        close += error < 1e-3;
        within_5 += error < 0.05;
      }
      std::printf(
          "[scale %g%s] of %zu valid pixels, %zu within 0.1%% and %zu within 5%% of the metric depth times "
          "the scale\n",
          scale, method.c_str(), valid, close, within_5);
      EXPECT_GT(valid, metric.size() / 3);
      EXPECT_GE(close, 0.9 * valid);
      EXPECT_GE(within_5, 0.999 * valid);
    }
  }
  // reconstruct takes one sweep for the scene from its references' points;
  // eval-scene --align global scores the 0.05x reconstruction against the
  // metric ground truth as it scores the metric one with the same alignment.
  const std::string views = " --method classic --size 192x128 --labels 32 --views 00150.png 00152.png";
  const std::string scene = scaled_sequence(dir_ / "recon_scene", 0.05);
  const Result r = vkdps("reconstruct " + scene + " -o " + path("recon") + views);
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("depth planes per view from the sparse points of 2 of 2 views: nearest planes 0.04136 to "),
            std::string::npos)
      << r.output;
  const std::string metric_scene = scaled_sequence(dir_ / "metric_scene", 1.0);
  ASSERT_EQ(vkdps("reconstruct " + metric_scene + " -o " + path("metric") + views + " -q").code, 0);
  auto score = [&](const std::string& args) {
    const Result e = vkdps("eval-scene " + args + " --json");
    EXPECT_EQ(e.code, 0) << e.output;
    return nlohmann::json::parse(e.output.substr(e.output.find('{')));
  };
  const auto metric = score(path("metric") + " " + metric_scene + " --align global");
  const auto scaled = score(path("recon") + " " + scene + " --align global");
  const auto unaligned = score(path("recon") + " " + scene);
  EXPECT_NEAR(scaled.at("scale").get<double>() / metric.at("scale").get<double>(), 20, 0.02);
  for (const char* field : {"mean_a1", "kept_a1", "accuracy", "completeness", "f_score"})
    EXPECT_NEAR(scaled.at(field).get<double>(), metric.at(field).get<double>(), 0.01) << field;
  EXPECT_GT(metric.at("f_score").get<double>(), 0.05);
  EXPECT_LT(unaligned.at("mean_a1").get<double>(), 0.05) << "0.05x depth against metres fails every threshold";
  // --scale 20 (the 0.05x model's metres per unit) makes it metric: it scores
  // as the metric model does without any alignment, in metres.
  const Result rescaled = vkdps("reconstruct " + scene + " -o " + path("rescaled") + views + " --scale 20");
  EXPECT_EQ(rescaled.code, 0);
  EXPECT_NE(rescaled.output.find("from the sparse points of 2 of 2 views: nearest planes 0.8272 to 0.8324 m"),
            std::string::npos)
      << rescaled.output;
  const Result run_rescaled =
      vkdps("run " + scene + " -o " + path("run_rescaled") + " --method classic --size 192x128 --labels 32 --scale 20");
  EXPECT_NE(run_rescaled.output.find("depth planes 0.8272 to 25.64 m plus infinity"), std::string::npos)
      << run_rescaled.output;
  const auto metric_unaligned = score(path("metric") + " " + metric_scene);
  const auto rescaled_score = score(path("rescaled") + " " + scene);
  for (const char* field : {"mean_a1", "kept_a1", "accuracy", "completeness", "f_score"})
    EXPECT_NEAR(rescaled_score.at(field).get<double>(), metric_unaligned.at(field).get<double>(), 0.01) << field;
  // A --min-depth far beyond the scene (planes from 5.2 m; it lies at 1-2 m) is warned about.
  const Result wrong = vkdps("run " + sample(kSequence) + " -o " + path("wrong") +
                             " --method classic --size 192x128 --labels 32 --min-depth 5 -q");
  EXPECT_EQ(wrong.code, 0);
  EXPECT_NE(wrong.output.find("of the valid pixels lie on the nearest plane: the depth range is probably wrong (try a "
                              "smaller --min-depth)"),
            std::string::npos)
      << wrong.output;
}

// ---------------------------------------------------------------- scale

// A camera's centre in the world, C = -R^T t.
std::array<double, 3> camera_centre(const std::array<double, 12>& pose) {
  std::array<double, 3> c{};
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) c[r] -= pose[4 * k + r] * pose[4 * k + 3];
  return c;
}

// The number after `label` in `text` (0 when absent).
double number_after(const std::string& text, const std::string& label) {
  const size_t at = text.find(label);
  return at == std::string::npos ? 0 : std::stod(text.substr(at + label.size()));
}

// The sequence with its translations and points divided by 20, i.e. 20 m per
// unit: the true camera centres of the metric sample, rotated and shifted as
// GPS or a survey would give them, recover 20 through the fitted similarity,
// and --scale takes the file `vkdps scale -o` wrote as it takes the number.
TEST_F(CliTest, ScaleFromReferenceCentres) {
  constexpr double k = 20;
  const std::string scene = scaled_sequence(dir_ / "scene", 1 / k);
  const io::Scene metric = io::load_scene(sample(kSequence));
  // A rotation of 0.7 rad about (1, 2, 3)/|.|, then a shift.
  const double angle = 0.7, n = std::sqrt(14.0), a[3] = {1 / n, 2 / n, 3 / n};
  const double c = std::cos(angle), s = std::sin(angle);
  const double Q[3][3] = {
      {c + a[0] * a[0] * (1 - c), a[0] * a[1] * (1 - c) - a[2] * s, a[0] * a[2] * (1 - c) + a[1] * s},
      {a[1] * a[0] * (1 - c) + a[2] * s, c + a[1] * a[1] * (1 - c), a[1] * a[2] * (1 - c) - a[0] * s},
      {a[2] * a[0] * (1 - c) - a[1] * s, a[2] * a[1] * (1 - c) + a[0] * s, c + a[2] * a[2] * (1 - c)}};
  std::string reference = "# IMAGE_NAME X Y Z (metres)\n\n";
  for (size_t i = metric.views.size(); i-- > 0;) {  // another order than the model's
    const auto centre = camera_centre(metric.views[i].pose);
    char line[200];
    double world[3] = {512000, 5400000, 210};
    for (int r = 0; r < 3; ++r)
      for (int j = 0; j < 3; ++j) world[r] += Q[r][j] * centre[j];
    std::snprintf(line, sizeof line, "%s %.17g %.17g %.17g\n", metric.views[i].name.c_str(), world[0], world[1],
                  world[2]);
    reference += line;
  }
  write_text(path("reference.txt"), reference);
  const Result r = vkdps("scale " + scene + " --reference " + path("reference.txt") + " -o " + path("scale.json"));
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NEAR(number_after(r.output, "metres per unit: ") / k, 1, 1e-6) << r.output;
  EXPECT_LT(number_after(r.output, "RMS residual: "), 1e-6) << r.output;
  EXPECT_NE(r.output.find("5 images of " + scene), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("use it: vkdps reconstruct " + scene + " -o OUT_M --scale 20"), std::string::npos);
  std::ifstream file(path("scale.json"));
  const auto json = nlohmann::json::parse(file);
  EXPECT_NEAR(json.at("metres_per_unit").get<double>() / k, 1, 1e-8);
  EXPECT_EQ(json.at("computed_from"), "reference");
  EXPECT_EQ(json.at("images"), 5);
  // A reconstruction folder stands for its scene.
  fs::create_directories(path("recon"));
  write_text(path("recon/reconstruct.json"),
             nlohmann::json{{"scene", scene}, {"width", 0}, {"height", 0}, {"views", nlohmann::json::array()}}.dump());
  const Result from_out = vkdps("scale " + path("recon") + " --reference " + path("reference.txt"));
  EXPECT_NEAR(number_after(from_out.output, "metres per unit: ") / k, 1, 1e-6) << from_out.output;
  // The file as --scale: the same planes in metres as --scale 20 (SweepFromSparsePointsFollowsTheModelsScale).
  const Result run = vkdps("run " + scene + " -o " + path("run") +
                           " --method classic --size 192x128 --labels 32 --scale " + path("scale.json"));
  EXPECT_EQ(run.code, 0) << run.output;
  EXPECT_NE(run.output.find("depth planes 0.8272 to 25.64 m plus infinity"), std::string::npos) << run.output;
}

// Each way a reference file or a scale file cannot fix the scale is refused, named.
TEST_F(CliTest, ScaleRefusesDegenerateReferences) {
  const std::string scene = sample(kSequence);
  const std::pair<std::string, std::string> kCases[] = {
      {"00150.png 0 0 0\n00152.png 1 0 0\n", "2 image(s) with a centre; a scale, rotation and shift need at least 3"},
      {"00150.png 0 0 0\n00152.png 1 0 0\nnope.png 0 1 0\n", "ref.txt:3: image nope.png is not in the scene"},
      {"00150.png 0 0 0\n# x\n00152.png 1 0 0\n00150.png 0 1 0\n",
       "ref.txt:4: image 00150.png is given again (first on line 1)"},
      {"00150.png 0 0 0\n00152.png 1 1 1\n00154.png 2 2 2\n00156.png -3 -3 -3\n",
       "the 4 reference centres lie on one line"},
      {"00150.png 5 5 5\n00152.png 5 5 5\n00154.png 5 5 5\n", "the 3 reference centres coincide"},
      {"00150.png 0 0\n", "ref.txt:1: expected IMAGE_NAME X Y Z (4 fields), found 3"},
      {"00150.png 0 x 0\n", "ref.txt:1: expected a finite number for Y, found 'x'"},
      {"00150.png 0 nan 0\n", "ref.txt:1: expected a finite number for Y, found 'nan'"},
  };
  for (const auto& [text, message] : kCases) {
    write_text(path("ref.txt"), text);
    expect_error(vkdps("scale " + scene + " --reference " + path("ref.txt") + " -o " + path("s.json")), 2, message);
    EXPECT_FALSE(fs::exists(path("s.json")));
  }
  // The model's own centres on one line: three views of one camera moved along its x axis.
  const std::string line_scene = copy_scene(kSequence);
  std::string images = "# one line\n";
  for (int i = 0; i < 3; ++i)
    images += std::to_string(26 + 2 * i) + " 1 0 0 0 " + std::to_string(i) + " 0 0 1 0015" + std::to_string(2 * i) +
              ".png\n\n";
  write_text(line_scene + "/sparse/images.txt", images);
  write_text(path("ref.txt"), "00150.png 0 0 0\n00152.png 1 0 0\n00154.png 0 1 0\n");
  expect_error(vkdps("scale " + line_scene + " --reference " + path("ref.txt")), 2,
               "the model's centres of its 3 images lie on one line");
  // The scale file never goes into the scene folder; one of --distance and --reference.
  write_text(path("ref.txt"), "00150.png 0 0 0\n00152.png 1 0 0\n00154.png 0 1 0\n");
  expect_error(vkdps("scale " + line_scene + " --reference " + path("ref.txt") + " -o " + line_scene + "/s.json"), 2,
               "the scale file's folder");
  EXPECT_FALSE(fs::exists(line_scene + "/s.json"));
  expect_error(vkdps("scale " + scene), 2, "give one of --distance VIEW U1,V1 U2,V2 METRES and --reference FILE");
  // --scale FILE: a file that is no scale file, or holds no usable one, is named (exit 2).
  const std::pair<std::string, std::string> kFiles[] = {
      {"{}", "not a scale file written by vkdps scale"},
      {"{\"metres_per_unit\": \"2\"}", "metres_per_unit is not a number"},
      {"{\"metres_per_unit\": -1}", "metres_per_unit -1 is not a number in (0, 1e30]"},
      {"[[[[[[[[1]]]]]]]]", "nested too deep"},
  };
  for (const auto& [text, message] : kFiles) {
    write_text(path("bad.json"), text);
    for (const std::string& command : {"run " + scene + " -o " + path("out") + " --method classic",
                                       "reconstruct " + scene + " -o " + path("out") + " --method classic"}) {
      const Result r = vkdps(command + " --scale " + path("bad.json"));
      EXPECT_EQ(r.code, 2);
      EXPECT_NE(r.output.find("--scale: " + path("bad.json") + ": " + message), std::string::npos) << r.output;
    }
  }
  const Result missing = vkdps("run " + scene + " -o " + path("out") + " --method classic --scale " + path("none"));
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.output.find("--scale: " + path("none") + ": cannot open"), std::string::npos) << missing.output;
  EXPECT_FALSE(fs::exists(path("out")));
}

// The world point (metres) of pixel (u, v) of a view of the metric sample at depth z (metres).
std::array<double, 3> world_point(const io::SceneView& view, int u, int v, double z) {
  const double camera[3] = {(u - view.K[2]) / view.K[0] * z, (v - view.K[5]) / view.K[4] * z, z};
  std::array<double, 3> world{};
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) world[r] += view.pose[4 * k + r] * (camera[k] - view.pose[4 * k + 3]);
  return world;
}

double distance_between(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

// One known distance between two pixels of 00150.png fixes the scale of the
// sequence divided by 20 (20 m per unit). From a classic reconstruction at a
// third of the size, pairs on textured surfaces seen by its neighbours give it
// within 6%: its depth lies 6% beyond the sample's ground truth
// (`eval-scene --align global` scales it by 0.94), so one distance does no better. With a
// known depth map (at the reconstruction's size or the image's own) it comes
// back exactly, also from a reconstruction made with --scale 2, whose depth
// is in that guess's metres.
TEST_F(CliTest, ScaleFromAKnownDistance) {
  constexpr double k = 20;
  const std::string scene = scaled_sequence(dir_ / "scene", 1 / k);
  const std::string out = path("out");
  ASSERT_EQ(vkdps("reconstruct " + scene + " -o " + out +
                  " --method classic --size 192x128 --labels 32 --views 00150.png 00152.png -q")
                .code,
            0);
  const io::Scene metric = io::load_scene(sample(kSequence));
  const DepthMap truth = io::read_depth(sample(kSequence) + "/depth/00150.png");
  ASSERT_EQ(truth.width, 540);
  const int kPairs[][4] = {{360, 300, 62, 250}, {340, 220, 100, 300}, {300, 320, 40, 220}, {480, 300, 200, 300}};
  // The scale from the distance between the pair's points, at the ground truth's depth or at `depth` metres.
  auto scale_of = [&](const std::string& folder, const int(&p)[4], double depth = 0) {
    const auto z = [&](int u, int v) { return depth > 0 ? depth : truth.values[v * 540 + u]; };
    const double length = distance_between(world_point(metric.views[0], p[0], p[1], z(p[0], p[1])),
                                           world_point(metric.views[0], p[2], p[3], z(p[2], p[3])));
    char args[200];
    std::snprintf(args, sizeof args, " --distance 00150.png %d,%d %d,%d %.17g", p[0], p[1], p[2], p[3], length);
    const Result r = vkdps("scale " + folder + args);
    EXPECT_EQ(r.code, 0) << r.output;
    return number_after(r.output, "metres per unit: ");
  };
  for (const auto& p : kPairs) {
    ASSERT_GT(truth.values[p[1] * 540 + p[0]], 0);
    ASSERT_GT(truth.values[p[3] * 540 + p[2]], 0);
    EXPECT_NEAR(scale_of(out, p) / k, 1, 0.06) << p[0] << "," << p[1] << " " << p[2] << "," << p[3];
  }
  const Result written = vkdps("scale " + out + " --distance 00150.png 340,220 100,300 1.5 -o " + path("s.json"));
  EXPECT_NE(written.output.find("use it: vkdps reconstruct " + scene + " -o OUT_M --scale"), std::string::npos);
  const auto json = nlohmann::json::parse(std::ifstream(path("s.json")));
  EXPECT_EQ(json.at("computed_from"), "distance");
  EXPECT_EQ(json.at("view"), "00150.png");
  EXPECT_NEAR(json.at("metres_per_unit").get<double>() / number_after(written.output, "metres per unit: "), 1, 1e-8);

  // A wall 1.5 m in front of the camera as the depth map, in the model's units or in the metres of a
  // --scale R, at the reconstruction's size or the image's own.
  auto record = nlohmann::json::parse(std::ifstream(out + "/reconstruct.json"));
  auto exact = [&](double recorded_scale, int width, int height) {
    fs::remove_all(path("gt"));
    fs::create_directories(path("gt/depth"));
    record["scale"] = recorded_scale, record["width"] = width, record["height"] = height;
    write_text(path("gt/reconstruct.json"), record.dump());
    const double z = 1.5 / k * (recorded_scale > 0 ? recorded_scale : 1);
    const int w = width > 0 ? width : 540, h = width > 0 ? height : 360;
    io::write_depth_npy(path("gt/depth/00150.npy"),
                        DepthMap{w, h, std::vector<float>(static_cast<size_t>(w) * h, static_cast<float>(z))});
    for (const auto& p : kPairs) EXPECT_NEAR(scale_of(path("gt"), p, 1.5) / k, 1, 1e-6);
  };
  exact(0, 192, 128);
  exact(2, 0, 0);
  // A hole around a point.
  DepthMap holed = io::read_depth(path("gt/depth/00150.npy"));
  for (int y = 210; y < 230; ++y)
    for (int x = 330; x < 350; ++x) holed.values[y * 540 + x] = 0;
  io::write_depth_npy(path("gt/depth/00150.npy"), holed);
  expect_error(vkdps("scale " + path("gt") + " --distance 00150.png 100,300 340,220 1"), 2,
               "point 2 (340, 220) of 00150.png has no valid depth within 2 pixels in its depth map");

  const std::pair<std::string, std::string> kCases[] = {
      {out + " --distance 00154.png 1,1 2,2 1", "view 00154.png was not reconstructed in " + out},
      {out + " --distance 00150.png 540,10 2,2 1", "point 1 (540, 10) of 00150.png lies outside its 540x360 image"},
      {out + " --distance 00150.png 340,220 340,220 1", "are one point in the model"},
      {out + " --distance 00150.png 340:220 2,2 1", "--distance point 1: '340:220' is not U,V"},
      {out + " --distance 00150.png 1,1 2,x 1", "--distance point 2 V: 'x' is not a finite number"},
      {out + " --distance 00150.png 1,1 2,2 0", "--distance METRES: '0' is not positive"},
      {scene + " --distance 00150.png 1,1 2,2 1", scene + "/reconstruct.json"},
  };
  for (const auto& [args, message] : kCases) expect_error(vkdps("scale " + args), 2, message);
}

// A view the model has no points for (00154: the points are 00150's and
// 00152's) shares none with any view: it gets neighbours from the poses and
// its sweep from the points its neighbours see in its image, where before it
// was skipped (and run used the metric default). Its nearest plane falls a
// margin in front of the near end of its true depth.
TEST_F(CliTest, ViewWithoutPointsTakesItsNeighboursPoints) {
  const std::string scene = scaled_sequence(dir_ / "scene", 1.0);
  const Result r = vkdps("reconstruct " + scene + " -o " + path("out") +
                         " --method classic --size 192x128 --labels 32 --views 00154.png");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("from the sparse points of 0 of 1 views, of 1 from their neighbours' points in them: "),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("1 view(s) done"), std::string::npos) << r.output;
  const auto manifest = nlohmann::json::parse(read_bytes(path("out/reconstruct.json")));
  const double nearest_plane = manifest.at("views").at(0).at("min_depth").get<double>() * 32 / 31;
  std::vector<float> truth = io::read_depth(scene + "/depth/00154.png").values;
  truth.erase(std::remove(truth.begin(), truth.end(), 0.0f), truth.end());
  std::sort(truth.begin(), truth.end());
  const double near = truth[truth.size() / 50], median = truth[truth.size() / 2];
  std::printf("[range] 00154: nearest plane %.4f m; its true depth: 2nd percentile %.4f, median %.4f m\n",
              nearest_plane, near, median);
  EXPECT_GE(nearest_plane, 0.6 * near);
  EXPECT_LE(nearest_plane, near);
  // run does the same with its sources.
  const Result run = vkdps("run " + scene + " -o " + path("run") +
                           " --method classic --size 192x128 --labels 32 --ref 00154.png --src 00152.png");
  ASSERT_EQ(run.code, 0) << run.output;
  EXPECT_NE(run.output.find("from 424 sparse points of the sources in 00154.png"), std::string::npos) << run.output;
}

// Bad input stops the run with exit 2, naming the culprit, before the device is opened.
TEST_F(CliTest, ReconstructBadInputStopsBeforeTheDevice) {
  const std::string base = " -o " + path("out") + " --method classic" + kSmall;
  auto before_device = [](const Result& r) { EXPECT_EQ(r.output.find("device "), std::string::npos); };
  std::string scene = copy_scene(kSequence);
  write_text(scene + "/images/00154.png", "not a png");
  auto r = vkdps("reconstruct " + scene + base);
  expect_error(r, 2, "00154.png");
  before_device(r);
  fs::remove(scene + "/images/00154.png");
  expect_error(vkdps("reconstruct " + scene + base), 2, "00154.png does not exist");
  fs::copy(sample(kSequence) + "/images/00154.png", scene + "/images/00154.png");

  std::string images = read_bytes(scene + "/sparse/images.txt");
  images.replace(images.find("-3.792415343"), 12, "nan");
  write_text(scene + "/sparse/images.txt", images);
  r = vkdps("reconstruct " + scene + base);
  expect_error(r, 2, "images.txt:6");
  before_device(r);

  write_text(path("pairs.txt"), "2\n0\n1 1 0.5\n1\n1 1 0.5\n");
  r = vkdps("reconstruct " + sample(kSequence) + base + " --pairs " + path("pairs.txt"));
  expect_error(r, 2, "pairs.txt:5: view 1 is listed as its own neighbour");
  before_device(r);
  expect_error(vkdps("reconstruct " + sample(kSequence) + base + " --views 00999.png"), 2, "00999.png");
  expect_error(vkdps("reconstruct " + sample(kSequence) + base + " --shard 3/2"), 2, "--shard 3/2");
  EXPECT_FALSE(fs::exists(path("out/depth")));
}

// A parse error of CLI11's own (exit 2, the option named) or one of vkdps's.
void expect_refused(const Result& r, const std::string& fragment) {
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.output.find(fragment), std::string::npos) << "message should mention '" << fragment << "'";
}

// Every integer is plain decimal within its type's range: sscanf and strtol would read
// 2/4294967298 as 2/2, 010 as 8 and 0x40 as 64.
TEST_F(CliTest, IntegerOptionsAreParsedStrictly) {
  const std::string run = "run " + sample("mvs_test_00000") + " -o " + path("out") + " --method classic";
  const std::string rec = "reconstruct " + sample(kSequence) + " -o " + path("out") + " --method classic";
  const std::pair<std::string, std::string> kCases[] = {
      {rec + " --shard 2/4294967298", "--shard 2/4294967298: expected I/N"},
      {rec + " --shard 1/2x", "--shard 1/2x: expected I/N"},
      {rec + " --shard ' 1/2'", "--shard  1/2: expected I/N"},
      {rec + " --size 4294967936x480", "--size 4294967936x480: expected WIDTHxHEIGHT"},
      {run + " --size 4294967936x480", "--size 4294967936x480: expected WIDTHxHEIGHT"},
      {run + " --size 640x480x", "--size 640x480x: expected WIDTHxHEIGHT"},
      {run + " --size ' 64x64'", "--size  64x64: expected WIDTHxHEIGHT"},
      {run + " --labels 4294967298", "--labels: '4294967298' is not a whole number in [2, 1024]"},
      {run + " --labels 0x40", "--labels: '0x40' is not a whole number"},
      {run + " --labels 1e3", "--labels: '1e3' is not a whole number"},
      {rec + " --neighbours 4294967297", "--neighbours: '4294967297' is not a whole number in [1, 64]"},
      {rec + " --every -1", "--every: '-1' is not a whole number in [1, 2147483647]"},
      {rec + " --every 4294967297", "--every: '4294967297' is not a whole number"},
      {"make-weights --random " + path("w.vkdpsw") + " --seed -1", "--seed: '-1' is not a whole number"},
      {"make-weights --random " + path("w.vkdpsw") + " --seed 4294967296", "--seed: '4294967296' is not"},
      {"tune --size 4294967936x480", "--size 4294967936x480: expected WIDTHxHEIGHT"},
      {"fuse " + path("out") + " --min-consistent 3.5", "--min-consistent: '3.5' is not a whole number in [0, 64]"},
  };
  for (const auto& [args, message] : kCases) expect_refused(vkdps(args), message);
  EXPECT_FALSE(fs::exists(path("out")));
  EXPECT_FALSE(fs::exists(path("w.vkdpsw")));
  // A leading zero is decimal, not octal.
  const Result r = vkdps(run + " --labels 010 --size 160x128");
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.output.find("160x128, 10 labels"), std::string::npos) << r.output;
}

// An empty path or name is refused naming its option: "" meant the default (--ref "" ran the
// first view) or reached the file system ("vkdps: : Invalid argument", exit 1).
TEST_F(CliTest, EmptyPathsAndNamesAreRefused) {
  const std::string run = "run " + sample("mvs_test_00000") + " --method classic";
  for (const std::string& args :
       {run + " -o ''", run + " -o " + path("out") + " --ref ''", run + " -o " + path("out") + " --src ''",
        "run '' -o " + path("out"), "convert '' -o " + path("w.vkdpsw"), "eval-scene " + path("out") + " '' ",
        "reconstruct " + sample(kSequence) + " -o " + path("out") + " --views ''"}) {
    const Result r = vkdps(args);
    EXPECT_EQ(r.code, 2) << args;
    EXPECT_NE(r.output.find("an empty value names nothing"), std::string::npos) << args;
  }
  EXPECT_FALSE(fs::exists(path("out")));
}

// Every file and folder under `root`, to see that a refused command changed nothing there.
std::vector<std::string> listing(const fs::path& root) {
  std::vector<std::string> names;
  for (const auto& entry : fs::recursive_directory_iterator(root)) names.push_back(entry.path().string());
  std::sort(names.begin(), names.end());
  return names;
}

// No output may replace an input: an output folder that is the scene, lies in it (through a
// link too) or holds it, a converted file that is its checkpoint by any name, error maps in
// the ground truth or the reconstruction's depth maps. Each is refused before any work.
TEST_F(CliTest, NoOutputReplacesAnInput) {
  fs::create_directories(path("parent"));
  const std::string scene = path("parent/scene");
  fs::copy(sample(kSequence), scene, fs::copy_options::recursive);
  fs::create_directory_symlink(scene, path("link"));
  const std::vector<std::string> before = listing(path("parent"));
  const std::string classic = " --method classic --size 160x128 -q";
  for (const std::string& out : {scene, scene + "/sub", scene + "/images", path("link") + "/sub", path("parent")}) {
    expect_error(vkdps("run " + scene + " -o " + out + classic), 2, "writing there could replace its files");
    expect_error(vkdps("reconstruct " + scene + " -o " + out + classic), 2, "writing there could replace its files");
  }
  EXPECT_EQ(listing(path("parent")), before);

  WeightsFile::save(path("w.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  const std::string weights = read_bytes(path("w.vkdpsw"));
  fs::create_symlink(path("w.vkdpsw"), path("w_link.vkdpsw"));
  fs::create_hard_link(path("w.vkdpsw"), path("w_hard.vkdpsw"));
  fs::create_directory_symlink(dir_, path("dir_link"));
  const std::pair<std::string, std::string> kSameFile[] = {
      {"w.vkdpsw", "w.vkdpsw"},          {"w_link.vkdpsw", "w.vkdpsw"},      {"w.vkdpsw", "w_hard.vkdpsw"},
      {"w.vkdpsw", "dir_link/w.vkdpsw"}, {"w.vkdpsw", "parent/../w.vkdpsw"},
  };
  for (const auto& [in, out] : kSameFile)
    expect_error(vkdps("convert " + path(in) + " -o " + path(out)), 2, "itself; writing it would replace the input");
  EXPECT_EQ(read_bytes(path("w.vkdpsw")), weights);

  ASSERT_EQ(vkdps("reconstruct " + scene + " -o " + path("out") + classic).code, 0);
  const std::vector<std::string> reconstruction = listing(path("out"));
  for (const std::string& maps : {scene + "/depth", scene, scene + "/images", path("link") + "/new"})
    expect_error(vkdps("eval-scene " + path("out") + " " + scene + " --error-maps " + maps), 2,
                 "is or lies inside the scene");
  expect_error(vkdps("eval-scene " + path("out") + " " + scene + " --error-maps " + path("out/depth")), 2,
               "is or lies inside the reconstruction's folder");
  EXPECT_EQ(listing(path("parent")), before);
  EXPECT_EQ(listing(path("out")), reconstruction);
  EXPECT_EQ(vkdps("eval-scene " + path("out") + " " + scene + " --error-maps " + path("out/errors")).code, 0);
}

// `vkdps run` checks the request against the estimator from the images' headers before
// decoding any: four black 8192 x 8192 PNGs (a few hundred KB each) took 2.7 GB of host memory
// before the device refused them, and --size 16384x4096 on a small scene 2.2 GB.
TEST_F(CliTest, RunChecksSizesBeforeDecoding) {
  const std::string scene = path("black");
  fs::create_directories(scene);
  ASSERT_TRUE(cv::imwrite(scene + "/0000.png", cv::Mat::zeros(8192, 8192, CV_8UC3)));
  std::string poses;
  for (int i = 1; i < 4; ++i) fs::copy_file(scene + "/0000.png", scene + "/000" + std::to_string(i) + ".png");
  for (int i = 0; i < 4; ++i) poses += "1 0 0 " + std::to_string(-0.1 * i) + " 0 1 0 0 0 0 1 0\n";
  write_text(scene + "/cam.txt", "8000 0 4095.5\n0 8000 4095.5\n0 0 1\n");
  write_text(scene + "/poses.txt", poses);
  WeightsFile::save(path("w.vkdpsw"), WeightsHeader{}, net::random_dpsnet_weights(5).tensors(), false);
  const std::pair<std::string, long> kCases[] = {
      {scene + " --method classic", kPeakRssMib},
      {scene + " --method patchmatch", kPeakRssMib},
      {scene + " --weights " + path("w.vkdpsw"), kPeakRssWithPipelinesMib},
      {sample("mvs_test_00000") + " --method classic --size 16384x4096", kPeakRssMib},
  };
  for (const auto& [args, limit] : kCases) {
    const Measured m = vkdps_measured("run " + args + " -o " + path("out") + " -q");
    EXPECT_EQ(m.result.code, 1);
    EXPECT_NE(m.result.output.find("vkdps: reference 000"), std::string::npos) << m.result.output;
    EXPECT_LT(m.peak_rss_mib, limit) << args;
    EXPECT_FALSE(fs::exists(path("out"))) << "nothing is written for a run that cannot start";
  }
  // A small reference with sources of another size: refused on their headers too.
  ASSERT_TRUE(cv::imwrite(scene + "/0000.png", cv::Mat::zeros(480, 640, CV_8UC3)));
  write_text(scene + "/cam.txt", "500 0 319.5\n0 500 239.5\n0 0 1\n");
  const Measured m = vkdps_measured("run " + scene + " --method classic -o " + path("out") + " -q");
  EXPECT_EQ(m.result.code, 2);
  EXPECT_NE(m.result.output.find("0001.png: 8192x8192, not the reference's 640x480"), std::string::npos);
  EXPECT_LT(m.peak_rss_mib, kPeakRssMib);
  EXPECT_FALSE(fs::exists(path("out")));
}

}  // namespace
}  // namespace vkdps::testing
