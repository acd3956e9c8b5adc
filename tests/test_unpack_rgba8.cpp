// unpack_rgba8.comp against its CPU reference and the host path's normalisation.
#include "gpu_test.hpp"
#include "net/dpsnet_input.hpp"
#include "ops/unpack_rgba8.hpp"
#include "reference/reference_ops.hpp"

namespace vkdps::testing {
namespace {

// Every image reaches the network through unpack_rgba8: each byte value in each
// channel, random alphas, against the reference and against the host path's
// normalisation (net::normalize_image), bit for bit.
TEST_F(GpuTest, UnpackRgba8MatchesReferenceAndHostNormalisation) {
  const size_t count = 256 * 3 + 1001;
  std::mt19937 rng(17);
  std::uniform_int_distribution<int> byte(0, 255);
  std::vector<uint8_t> rgb(3 * count);
  for (size_t i = 0; i < rgb.size(); ++i) rgb[i] = static_cast<uint8_t>(i < 256 * 3 ? i / 3 : byte(rng));
  std::vector<uint32_t> words = ops::pack_rgba8(rgb.data(), count);
  for (auto& word : words) word = (word & 0x00ffffffu) | (static_cast<uint32_t>(byte(rng)) << 24);
  vk::Buffer pixels = gpu().create_buffer(words.size() * 4);
  gpu().upload(pixels, words.data(), words.size() * 4);
  DeviceArray planes = poisoned(3 * count);
  run_ops([&](ops::OpContext& ctx) {
    ops::record_unpack_rgba8(ctx, {pixels.handle(), 0, words.size()}, planes.span(), count);
  });
  auto got = download(planes);
  EXPECT_TRUE(matches_reference(got, reference::unpack_rgba8(words.data(), count), "unpack_rgba8", 0.0));
  net::ViewInput view;
  view.width = static_cast<int>(count);
  view.height = 1;
  view.rgb = rgb.data();
  EXPECT_EQ(got, net::normalize_image(view)) << "the device and host paths must give the network identical input";
}

}  // namespace
}  // namespace vkdps::testing
