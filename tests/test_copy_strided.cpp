// copy_strided.comp against its CPU reference, and the recorder's split of a
// dispatch above the workgroup-count limit (with this simplest shader).
#include <cmath>
#include <limits>

#include "gpu_test.hpp"
#include "ops/copy_strided.hpp"
#include "reference/reference_ops.hpp"
#include "shaders/copy_strided.hpp"

namespace vkdps::testing {
namespace {

struct CopyCase {
  const char* name;
  size_t count, batches, src_stride, dst_stride;
};

class CopyStridedTest : public GpuTest, public ::testing::WithParamInterface<CopyCase> {};

// Against the reference, into a NaN-poisoned destination, so a missed element,
// a write past a block or into the gaps between blocks all fail.
TEST_P(CopyStridedTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(2);
  auto src = random_values(c.src_stride * (c.batches - 1) + c.count, rng);
  const size_t dst_size = c.dst_stride * (c.batches - 1) + c.count + 300;
  const std::vector<float> nan_filled(dst_size, std::numeric_limits<float>::quiet_NaN());
  DeviceArray s = upload(src), d = upload(nan_filled);
  run_ops([&](ops::OpContext& ctx) {
    ops::record_copy_strided(ctx, s.span(), d.span(), c.count, c.batches, c.src_stride, c.dst_stride);
  });
  auto got = download(d);
  auto want = reference::copy_strided(src.data(), nan_filled, c.count, c.batches, c.src_stride, c.dst_stride);
  size_t mismatches = 0;
  for (size_t i = 0; i < dst_size; ++i) mismatches += std::isnan(want[i]) ? !std::isnan(got[i]) : got[i] != want[i];
  EXPECT_EQ(mismatches, 0u) << c.name;
}

INSTANTIATE_TEST_SUITE_P(Layouts, CopyStridedTest,
                         ::testing::Values(CopyCase{"broadcast", 1000, 5, 0, 1300},
                                           CopyCase{"interleave", 777, 4, 800, 2000},
                                           CopyCase{"gather_packed", 64, 9, 100, 64}),
                         [](const auto& info) { return std::string(info.param.name); });

// More workgroups along x than maxComputeWorkGroupCount[0]: the recorder must
// split the dispatch (vkCmdDispatchBase) and cover every element.
TEST_F(GpuTest, DispatchAboveWorkgroupCountLimitIsSplit) {
  const size_t group = gpu().pipelines().get<shaders::copy_strided>().local_size()[0];
  const size_t count = (static_cast<size_t>(gpu().device().limits().maxComputeWorkGroupCount[0]) + 100) * group;
  std::vector<float> src(count);
  for (size_t i = 0; i < count; ++i) src[i] = static_cast<float>(i % 1000003);
  DeviceArray s = upload(src), d = poisoned(count);
  run_ops([&](ops::OpContext& ctx) { ops::record_copy_strided(ctx, s.span(), d.span(), count, 1, 0, 0); });
  EXPECT_TRUE(matches_reference(download(d), src, "copy above the workgroup-count limit", 0.0));
}

}  // namespace
}  // namespace vkdps::testing
