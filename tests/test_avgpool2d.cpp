// Parity of avgpool2d.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails.
#include "gpu_test.hpp"
#include "ops/avgpool2d.hpp"
#include "ops/upsample_bilinear.hpp"
#include "reference/reference_ops.hpp"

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
  DeviceArray in = upload(input), out = poisoned(expected.size());
  run_ops([&](ops::OpContext& ctx) { ops::record_avgpool2d(ctx, in.span(), out.span(), c.c, c.h, c.w, c.kernel); });
  EXPECT_TRUE(matches_reference(
      download(out), expected,
      "avgpool2d k" + std::to_string(c.kernel) + " " + std::to_string(c.h) + "x" + std::to_string(c.w)));
}

INSTANTIATE_TEST_SUITE_P(Shapes, AvgPoolTest,
                         ::testing::Values(PoolCase{5, 70, 93, 4}, PoolCase{3, 61, 83, 8}, PoolCase{2, 47, 50, 16},
                                           PoolCase{4, 64, 97, 32}, PoolCase{128, 32, 40, 32}));

}  // namespace
}  // namespace vkdps::testing
