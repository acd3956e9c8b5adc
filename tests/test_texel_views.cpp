// lavapipe compiles a variant of a pipeline for each combination of its texel views' static
// state (src/vk/buffer.hpp); vkdps keeps that state the same for every binding, so that one
// pipeline dispatched over tensors of any size compiles once. Counted here as the shaders
// llvmpipe writes to an empty Mesa shader cache: one entry per variant it compiled.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "gpu_test.hpp"
#include "ops/conv2d.hpp"
#include "ops/winograd_oc_lanes.hpp"
#include "runtime/gpu_context.hpp"
#include "vk/command_recorder.hpp"

namespace vkdps::testing {
namespace {

namespace fs = std::filesystem;

// One conv of a map h x w, with a residual added or not.
struct Dispatch {
  int h, w;
  bool residual = false;
};

// Compiled shaders in a Mesa disk cache folder (its index file aside).
size_t cached_shaders(const fs::path& folder) {
  size_t count = 0;
  for (const auto& entry : fs::recursive_directory_iterator(folder))
    if (entry.is_regular_file() && entry.path().filename() != "index") ++count;
  return count;
}

// 3x3 convs with weights in `layout` (a single-channel map in, two channels out), one
// submission per dispatch, on a fresh instance whose shader cache is an empty folder;
// returns the shaders llvmpipe compiled into it.
size_t shaders_compiled_for(const std::vector<Dispatch>& dispatches, ops::ConvLayout layout, const std::string& name) {
  const fs::path folder = fs::temp_directory_path() / ("vkdps_texel_views_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(folder);
  fs::create_directories(folder);
  setenv("MESA_SHADER_CACHE_DIR", folder.c_str(), 1);
  {
    GpuContextOptions options;
    options.validation = true;
    GpuContext context(options);
    std::mt19937 rng(3);
    const int in_c = 1, out_c = 2;
    const auto weights = random_values(static_cast<size_t>(out_c) * in_c * 9, rng);
    const auto packed = ops::pack_conv(in_c, out_c, 9, weights.data(), nullptr, nullptr, nullptr, layout);
    auto to_device = [&](const std::vector<float>& values) {
      vk::Buffer buffer = context.create_buffer(values.size() * 4);
      context.upload(buffer, values.data(), values.size() * 4);
      return buffer;
    };
    const vk::Buffer w = to_device(packed.weights), e = to_device(packed.epilogue);
    const ops::ConvWeights conv{
        {w.handle(), 0, packed.weights.size()}, {e.handle(), 0, packed.epilogue.size()}, layout};
    for (const Dispatch& d : dispatches) {
      const size_t pixels = static_cast<size_t>(d.h) * d.w;
      const vk::Buffer in = to_device(random_values(pixels * in_c, rng));
      const vk::Buffer res = to_device(random_values(pixels * out_c, rng));
      const vk::Buffer out = context.create_buffer(pixels * out_c * 4);
      vk::CommandRecorder recorder(context.device());
      ops::OpContext ctx{context.device(), context.pipelines(), recorder};
      recorder.begin();
      ops::record_conv2d(ctx, {in_c, out_c, 3, 1, 1, 1, ops::Activation::ReLU, d.residual}, conv,
                         {{in.handle(), 0, pixels * in_c},
                          {out.handle(), 0, pixels * out_c},
                          d.residual ? ops::DeviceSpan{res.handle(), 0, pixels * out_c} : ops::DeviceSpan{},
                          1,
                          d.h,
                          d.w});
      recorder.submit_and_wait();
    }
    EXPECT_EQ(context.validation_message_count(), 0u);
  }  // the instance goes, and llvmpipe's cache writes with it
  unsetenv("MESA_SHADER_CACHE_DIR");
  const size_t count = cached_shaders(folder);
  fs::remove_all(folder);
  return count;
}

// Why a test here cannot count lavapipe's variants, or nullptr.
const char* cannot_count_variants() {
  if (gpu().device().info().name.find("llvmpipe") == std::string::npos) return "counts lavapipe's compiled variants";
  const char* disabled = std::getenv("MESA_SHADER_CACHE_DISABLE");
  if (disabled != nullptr && std::string(disabled) != "false" && std::string(disabled) != "0")
    return "Mesa's shader cache is disabled (MESA_SHADER_CACHE_DISABLE)";
  return nullptr;
}

TEST(TexelViews, OnePipelineCompilesOnceForEveryTensorSize) {
  if (const char* why = cannot_count_variants()) GTEST_SKIP() << why;
  // The input's bytes: 48 x 80 gives neither a power-of-two buffer nor a range with bits 8-15
  // zero; 64 x 64 fills a power-of-two buffer, 128 x 128 too with those bits zero, and 48 x 84
  // is a power of two with the slack added. Each was once a variant of its own.
  constexpr auto kDirect = ops::ConvLayout::Direct;
  const size_t one = shaders_compiled_for({{48, 80}}, kDirect, "one");
  const size_t several = shaders_compiled_for({{48, 80}, {64, 64}, {128, 128}, {48, 84}}, kDirect, "several");
  ASSERT_GT(one, 0u) << "llvmpipe wrote nothing to the shader cache";
  EXPECT_EQ(several, one) << "a conv pipeline compiled anew for tensors of other sizes";
}

// In the oc-lanes kernel the residual is a push constant: a conv without one binds a texel
// view of the residual's format in its place (ops::unused_texels), so that both share the
// pipeline's one variant.
TEST(TexelViews, AnAbsentResidualKeepsThePipelinesVariant) {
  if (const char* why = cannot_count_variants()) GTEST_SKIP() << why;
  if (!ops::winograd_oc_lanes_supported(gpu().device())) GTEST_SKIP() << "the oc-lanes kernel needs subgroup shuffles";
  constexpr auto kOcLanes = ops::ConvLayout::WinogradOcLanes;
  const size_t with = shaders_compiled_for({{48, 80, true}}, kOcLanes, "residual");
  const size_t both = shaders_compiled_for({{48, 80, true}, {48, 80, false}}, kOcLanes, "both");
  ASSERT_GT(with, 0u) << "llvmpipe wrote nothing to the shader cache";
  EXPECT_EQ(both, with) << "a conv without a residual compiled a variant of its own";
}

}  // namespace
}  // namespace vkdps::testing
