// count_nonfinite.comp against its CPU reference: NaNs, infinities of both
// signs and the largest finite floats, a span off the binding alignment, and
// counts of several dispatches adding up in one slot.
#include <bit>
#include <cstdint>
#include <limits>

#include "gpu_test.hpp"
#include "ops/count_nonfinite.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::testing {
namespace {

uint32_t counter(const std::vector<float>& counts, size_t slot) { return std::bit_cast<uint32_t>(counts[slot]); }

TEST_F(GpuTest, CountNonfiniteMatchesReference) {
  std::mt19937 rng(3);
  std::vector<float> values = random_values(100003, rng, -1e38f, 1e38f);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (size_t i : {0, 1, 63, 64, 4095, 50000, 100002}) values[i] = nan;
  for (size_t i : {7, 128, 99999}) values[i] = inf;
  for (size_t i : {8, 70000}) values[i] = -inf;
  values[9] = std::numeric_limits<float>::max();
  values[10] = std::numeric_limits<float>::denorm_min();
  values[11] = -std::numeric_limits<float>::max();
  DeviceArray x = upload(values), counts = upload(std::vector<float>(4, 0.0f));
  run_ops([&](ops::OpContext& ctx) {
    ops::record_count_nonfinite(ctx, x.span(), counts.span(), 1);
    ops::record_count_nonfinite(ctx, x.span().sub(5, 3), counts.span(), 1);  // an unaligned span: one infinity
    ops::record_count_nonfinite(ctx, x.span().sub(9, 3), counts.span(), 2);  // extremes, all finite
  });
  const std::vector<float> got = download(counts);
  EXPECT_EQ(reference::count_nonfinite(values.data(), values.size()), 12u);
  EXPECT_EQ(counter(got, 0), 0u);
  EXPECT_EQ(counter(got, 1), reference::count_nonfinite(values.data(), values.size()) +
                                 reference::count_nonfinite(values.data() + 5, 3));
  EXPECT_EQ(counter(got, 2), 0u);
  EXPECT_EQ(counter(got, 3), 0u);
}

}  // namespace
}  // namespace vkdps::testing
