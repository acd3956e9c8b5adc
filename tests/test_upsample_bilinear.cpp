// Parity of upsample_bilinear.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails. Planar, and packed where the
// channels allow it.
#include "gpu_test.hpp"
#include "ops/conv_common.hpp"
#include "ops/upsample_bilinear.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct UpsampleCase {
  int c, h, w, oh, ow;
};

class UpsampleTest : public GpuTest, public ::testing::WithParamInterface<UpsampleCase> {};

TEST_P(UpsampleTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(4);
  auto input = random_values(static_cast<size_t>(c.c) * c.h * c.w, rng);
  auto expected = reference::upsample_bilinear(input.data(), c.c, c.h, c.w, c.oh, c.ow);
  for (auto layout : {ops::ChannelLayout::Planar, ops::ChannelLayout::Packed4}) {
    const bool packed = layout == ops::ChannelLayout::Packed4;
    if (packed && c.c % 4 != 0) continue;
    DeviceArray in = upload(packed ? ops::pack_channels4(input, 1, c.c, static_cast<size_t>(c.h) * c.w) : input);
    DeviceArray out = poisoned(expected.size());
    run_ops([&](ops::OpContext& ctx) {
      ops::record_upsample_bilinear(ctx, in.span(), out.span(), c.c, c.h, c.w, c.oh, c.ow, layout);
    });
    EXPECT_TRUE(matches_reference(
        download(out), packed ? ops::pack_channels4(expected, 1, c.c, static_cast<size_t>(c.oh) * c.ow) : expected,
        "upsample " + std::to_string(c.h) + "x" + std::to_string(c.w) + " -> " + std::to_string(c.oh) + "x" +
            std::to_string(c.ow) + (packed ? " packed" : " planar")));
  }
}

TEST_F(GpuTest, UpsamplePackedNeedsWholeTexels) {
  DeviceArray in = upload(std::vector<float>(6 * 4 * 4, 1.0f)), out = poisoned(6 * 8 * 8);
  EXPECT_THROW(run_ops([&](ops::OpContext& ctx) {
                 ops::record_upsample_bilinear(ctx, in.span(), out.span(), 6, 4, 4, 8, 8, ops::ChannelLayout::Packed4);
               }),
               Error);
}

INSTANTIATE_TEST_SUITE_P(Shapes, UpsampleTest,
                         ::testing::Values(UpsampleCase{4, 3, 5, 30, 41}, UpsampleCase{32, 1, 1, 15, 20},
                                           UpsampleCase{3, 9, 11, 36, 44}, UpsampleCase{2, 13, 7, 5, 3},
                                           UpsampleCase{5, 8, 8, 8, 8}));

}  // namespace
}  // namespace vkdps::testing
