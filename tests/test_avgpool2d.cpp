// Parity of avgpool2d.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails. Planar, and packed where the
// channels allow it.
#include "gpu_test.hpp"
#include "ops/avgpool2d.hpp"
#include "ops/conv_common.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct PoolCase {
  int c, h, w, kernel;
};

class AvgPoolTest : public GpuTest, public ::testing::WithParamInterface<PoolCase> {};

TEST_P(AvgPoolTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(3);
  auto input = random_values(static_cast<size_t>(c.c) * c.h * c.w, rng, -10.0f, 10.0f);
  auto expected = reference::avgpool2d(input.data(), c.c, c.h, c.w, c.kernel);
  for (auto layout : {ops::ChannelLayout::Planar, ops::ChannelLayout::Packed4}) {
    const bool packed = layout == ops::ChannelLayout::Packed4;
    if (packed && c.c % 4 != 0) continue;
    const size_t out_plane = static_cast<size_t>(c.h / c.kernel) * (c.w / c.kernel);
    DeviceArray in = upload(packed ? ops::pack_channels4(input, 1, c.c, static_cast<size_t>(c.h) * c.w) : input);
    DeviceArray out = poisoned(expected.size());
    run_ops([&](ops::OpContext& ctx) {
      ops::record_avgpool2d(ctx, in.span(), out.span(), c.c, c.h, c.w, c.kernel, layout);
    });
    EXPECT_TRUE(matches_reference(download(out), packed ? ops::pack_channels4(expected, 1, c.c, out_plane) : expected,
                                  "avgpool2d k" + std::to_string(c.kernel) + " " + std::to_string(c.h) + "x" +
                                      std::to_string(c.w) + (packed ? " packed" : " planar")));
  }
}

TEST_F(GpuTest, AvgPoolPackedNeedsWholeTexels) {
  DeviceArray in = upload(std::vector<float>(6 * 8 * 8, 1.0f)), out = poisoned(6 * 4 * 4);
  EXPECT_THROW(run_ops([&](ops::OpContext& ctx) {
                 ops::record_avgpool2d(ctx, in.span(), out.span(), 6, 8, 8, 2, ops::ChannelLayout::Packed4);
               }),
               Error);
}

INSTANTIATE_TEST_SUITE_P(Shapes, AvgPoolTest,
                         ::testing::Values(PoolCase{5, 70, 93, 4}, PoolCase{3, 61, 83, 8}, PoolCase{2, 47, 50, 16},
                                           PoolCase{4, 64, 97, 32}, PoolCase{128, 32, 40, 32},
                                           PoolCase{32, 60, 80, 2}));

}  // namespace
}  // namespace vkdps::testing
