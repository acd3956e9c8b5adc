// Parity with PyTorch: tests/reference/make_case.py builds a DPSNet with random
// weights and non-trivial BN statistics from docs/dpsnet.md, saves it as an
// official-layout checkpoint, renders views of a synthetic scene and computes
// the reference outputs in float64. Here the checkpoint goes through the real
// (C++) converter and loader, and both the Vulkan network and the CPU reference
// network must reproduce PyTorch's cost volumes and depth.
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "gpu_test.hpp"
#include "util/bounded_file.hpp"
#include "io/npy.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "reference/comparison.hpp"
#include "reference/dpsnet_reference.hpp"
#include "source_dir.hpp"
#include "net/dpsnet_weights.hpp"
#include "weights/checkpoint_conversion.hpp"

namespace vkdps::testing {
namespace {

namespace fs = std::filesystem;

void run_command(const std::string& command) {
  std::printf("[run] %s\n", command.c_str());
  std::fflush(stdout);
  ASSERT_EQ(std::system(command.c_str()), 0) << "command failed: " << command;
}

struct TorchCase {
  const char* name;
  int height, width, labels, views;
  float min_depth;
  int seed;
  const char* checkpoint_flags;  // checkpoint variant: format, key prefix, BN entries
};

struct Comparison {
  double cost = 0, refined = 0;            // max |a - b| / max |b|
  double depth_median = 0, depth_max = 0;  // relative error
};

Comparison compare(const std::vector<float>& cost, const std::vector<float>& refined, const std::vector<float>& depth,
                   const std::vector<float>& want_cost, const std::vector<float>& want_refined,
                   const std::vector<float>& want_depth) {
  Comparison c;
  c.cost = reference::relative_max_abs_error(cost, want_cost);
  c.refined = reference::relative_max_abs_error(refined, want_refined);
  const auto e = reference::relative_depth_error(depth, want_depth);
  c.depth_median = e.median;
  c.depth_max = e.max;
  return c;
}

void expect_parity(const Comparison& c, const std::string& what) {
  std::printf("[error] %-28s cost %.3g, refined %.3g, depth median %.3g, depth max %.3g\n", what.c_str(), c.cost,
              c.refined, c.depth_median, c.depth_max);
  EXPECT_LE(c.cost, 1e-4) << what;
  EXPECT_LE(c.refined, 1e-4) << what;
  EXPECT_LE(c.depth_median, 1e-4) << what;
  EXPECT_LE(c.depth_max, 1e-2) << what;
}

class TorchParityTest : public GpuTest, public ::testing::WithParamInterface<TorchCase> {};

TEST_P(TorchParityTest, VulkanAndCpuMatchPyTorch) {
  const auto& c = GetParam();
  const fs::path dir =
      fs::temp_directory_path() / ("vkdps_torch_" + std::string(c.name) + "_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string src = source_dir().string();
  run_command("/usr/bin/python3 " + src + "/tests/reference/make_case.py --height " + std::to_string(c.height) +
              " --width " + std::to_string(c.width) + " --labels " + std::to_string(c.labels) + " --views " +
              std::to_string(c.views) + " --min-depth " + std::to_string(c.min_depth) + " --seed " +
              std::to_string(c.seed) + " " + c.checkpoint_flags + " --out " + dir.string() + " > " +
              (dir / "make_case.log").string() + " 2>&1");
  // Through the C++ converter, as `vkdps convert` and Weights::load use it.
  const std::string checkpoint = (dir / "checkpoint.pth.tar").string();
  const std::vector<uint8_t> checkpoint_bytes = read_file_bounded(checkpoint, kMaxCheckpointBytes, "a checkpoint");
  WeightsFile weights = WeightsFile::parse(
      WeightsFile::serialize(WeightsHeader{}, net::convert_dpsnet_checkpoint(checkpoint_bytes, false, checkpoint),
                             false),
      checkpoint);

  auto load_u8 = [&](const std::string& name) {
    NpyArray a = read_npy((dir / name).string());
    EXPECT_EQ(a.dtype, "|u1");
    return a.bytes;
  };
  std::vector<std::vector<uint8_t>> pixels;
  pixels.push_back(load_u8("ref.npy"));
  for (int j = 0; j < c.views; ++j) pixels.push_back(load_u8("src" + std::to_string(j) + ".npy"));
  auto Ks = npy_as_double(read_npy((dir / "Ks.npy").string()));
  auto poses = npy_as_double(read_npy((dir / "poses.npy").string()));
  ASSERT_EQ(Ks.size(), 9u * (c.views + 1));
  ASSERT_EQ(poses.size(), 12u * (c.views + 1));
  net::DpsnetInput input;
  input.labels = c.labels;
  input.min_depth = c.min_depth;
  for (int v = 0; v <= c.views; ++v) {
    net::ViewInput view;
    view.width = c.width;
    view.height = c.height;
    view.rgb = pixels[v].data();
    std::copy(Ks.begin() + 9 * v, Ks.begin() + 9 * (v + 1), view.K.begin());
    std::copy(poses.begin() + 12 * v, poses.begin() + 12 * (v + 1), view.pose.begin());
    if (v == 0)
      input.reference = view;
    else
      input.sources.push_back(view);
  }
  auto want_depth = npy_as_float(read_npy((dir / "depth.npy").string()));
  auto want_cost = npy_as_float(read_npy((dir / "cost.npy").string()));
  auto want_refined = npy_as_float(read_npy((dir / "refined.npy").string()));

  net::DeviceWeights device_weights(gpu(), weights);
  net::DpsnetVulkan vulkan(gpu(), device_weights);
  net::DpsnetOptions options;
  options.volumes = true;
  auto got = vulkan.run(input, options);
  ASSERT_EQ(got.cost.size(), want_cost.size());
  ASSERT_EQ(got.depth.size(), want_depth.size());
  expect_parity(compare(got.cost, got.refined, got.depth, want_cost, want_refined, want_depth), "vulkan vs pytorch");

  auto cpu = reference::dpsnet_forward(weights, input);
  expect_parity(compare(cpu.cost, cpu.refined, cpu.depth, want_cost, want_refined, want_depth),
                "cpu reference vs pytorch");
  expect_parity(compare(got.cost, got.refined, got.depth, cpu.cost, cpu.refined, cpu.depth), "vulkan vs cpu reference");
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, TorchParityTest,
    ::testing::Values(
        // The released checkpoint's own flavour: legacy (pre-1.6) format, DataParallel's module. prefix.
        TorchCase{"128x160_L16_1view_legacy", 128, 160, 16, 1, 0.5f, 0, "--module-prefix"},
        // Zip format, bare keys, no num_batches_tracked (PyTorch 0.4.0 checkpoints); every
        // view with its own camera (focal length and principal point), so K_ref and K_src
        // must each be used where they belong.
        TorchCase{"144x192_L24_2views_zip_per_view_K", 144, 192, 24, 2, 0.5f, 1,
                  "--zip --drop-num-batches-tracked --per-view-intrinsics"}),
    [](const auto& info) { return std::string(info.param.name); });

}  // namespace
}  // namespace vkdps::testing
