// Parity of conv3d.comp and conv3d_winograd.comp with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails.
#include "conv_test_util.hpp"
#include "ops/conv3d.hpp"
#include "ops/winograd_oc_lanes.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

struct Conv3dCase {
  const char* name;
  int depth, in_c, h, w, out_c;
  ops::Activation activation;
  bool bn, residual;
  int max_labels_per_dispatch;
};

class Conv3dTest : public GpuTest, public ::testing::WithParamInterface<Conv3dCase> {};

TEST_P(Conv3dTest, MatchesReference) {
  const auto& c = GetParam();
  for (const ops::ConvKernel& kernel : kernels_to_test(true, true)) {
    std::mt19937 rng(99);
    ConvLayer layer = make_layer(c.in_c, c.out_c, 27, false, c.bn, rng, kernel);
    auto input = random_values(static_cast<size_t>(c.depth) * c.in_c * c.h * c.w, rng);
    const size_t out_count = static_cast<size_t>(c.depth) * c.out_c * c.h * c.w;
    auto residual = random_values(out_count, rng);
    auto expected = reference::conv3d(input.data(), c.depth, c.in_c, c.h, c.w, layer.weights.data(), c.out_c,
                                      reference_epilogue(layer, c.activation, c.residual ? residual.data() : nullptr));
    DeviceArray in = upload(input), res = upload(residual), out = poisoned(out_count);
    ops::Conv3dArgs args{in.span(), out.span(), res.span(), c.depth, c.h, c.w, c.max_labels_per_dispatch};
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {c.in_c, c.out_c, c.activation, c.residual}, layer.device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected, std::string("conv3d ") + c.name + kernel_label(kernel)));
  }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, Conv3dTest,
    ::testing::Values(Conv3dCase{"dres0_64to32_relu", 5, 64, 9, 13, 32, ops::Activation::ReLU, true, false, 0},
                      Conv3dCase{"dres_32_residual_chunked", 7, 32, 11, 17, 32, ops::Activation::None, true, true, 2},
                      Conv3dCase{"classify_32to1", 6, 32, 10, 7, 1, ops::Activation::None, false, false, 4},
                      Conv3dCase{"odd_channels_single_label", 1, 5, 3, 5, 11, ops::Activation::ReLU, true, true, 0},
                      // Winograd-specific: maps that are no multiple of the 2x2 tile or of a strip, label
                      // chunks of 1 and 3 (halo labels at each chunk edge), a 1x1 map.
                      Conv3dCase{"wino_ragged_chunk3", 8, 12, 7, 21, 20, ops::Activation::ReLU, true, true, 3},
                      Conv3dCase{"wino_chunk1", 4, 9, 6, 9, 16, ops::Activation::None, false, true, 1},
                      Conv3dCase{"wino_1x1_map", 3, 8, 1, 1, 8, ops::Activation::ReLU, true, false, 0},
                      // Two 8-channel output blocks per invocation (>= 96 input channels).
                      Conv3dCase{"wino_block_pairs", 5, 96, 6, 13, 12, ops::Activation::ReLU, true, true, 2}),
    [](const auto& info) { return std::string(info.param.name); });

// Few output channels (a 4-channel tile), a width that is no multiple of the pixel
// tile, label chunks, and the residual aliasing the output (out = conv(x) + out).
TEST_F(GpuTest, Conv3dResidualAliasingOutput) {
  for (const ops::ConvKernel& kernel : kernels_to_test(true, true)) {
    std::mt19937 rng(17);
    const int depth = 5, in_c = 6, out_c = 4, h = 7, w = 19;
    ConvLayer layer = make_layer(in_c, out_c, 27, false, true, rng, kernel);
    auto input = random_values(static_cast<size_t>(depth) * in_c * h * w, rng);
    auto initial = random_values(static_cast<size_t>(depth) * out_c * h * w, rng);
    auto expected = reference::conv3d(input.data(), depth, in_c, h, w, layer.weights.data(), out_c,
                                      reference_epilogue(layer, ops::Activation::None, initial.data()));
    DeviceArray in = upload(input), out = upload(initial);
    ops::Conv3dArgs args{in.span(), out.span(), out.span(), depth, h, w, 2};
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {in_c, out_c, ops::Activation::None, true}, layer.device(), args);
    });
    EXPECT_TRUE(
        matches_reference(download(out), expected, std::string("conv3d residual = output") + kernel_label(kernel)));
  }
}

// Packed and planar labels in every combination, with a residual after the activation,
// over label chunks with their halo labels.
TEST_F(GpuTest, Conv3dPackedChannelLayouts) {
  using L = ops::ChannelLayout;
  const int depth = 5, in_c = 8, h = 7, w = 19, out_c = 12;
  for (L in_layout : {L::Planar, L::Packed4})
    for (L out_layout : {L::Planar, L::Packed4})
      for (const ops::ConvKernel& kernel : winograd_kernels(true)) {
        std::mt19937 rng(17);
        ConvLayer layer = make_layer(in_c, out_c, 27, false, true, rng, kernel);
        auto input = random_values(static_cast<size_t>(depth) * in_c * h * w, rng);
        auto residual = random_values(static_cast<size_t>(depth) * out_c * h * w, rng);
        auto expected = reference::conv3d(input.data(), depth, in_c, h, w, layer.weights.data(), out_c,
                                          reference_epilogue(layer, ops::Activation::ReLU, residual.data()));
        const bool packed_out = out_layout == L::Packed4;
        DeviceArray in = upload(in_layout == L::Packed4 ? pack4(input, depth, in_c, h, w) : input);
        DeviceArray res = upload(packed_out ? pack4(residual, depth, out_c, h, w) : residual);
        DeviceArray out = poisoned(expected.size());
        ops::Conv3dArgs args{in.span(), out.span(), res.span(), depth, h, w, 2};
        args.input_layout = in_layout;
        args.output_layout = out_layout;
        run_ops([&](ops::OpContext& ctx) {
          ops::record_conv3d(ctx, {in_c, out_c, ops::Activation::ReLU, true}, layer.device(), args);
        });
        EXPECT_TRUE(matches_reference(download(out), packed_out ? pack4(expected, depth, out_c, h, w) : expected,
                                      std::string("conv3d in ") + (in_layout == L::Packed4 ? "packed" : "planar") +
                                          ", out " + (packed_out ? "packed" : "planar") + kernel_label(kernel)));
      }
}

// The direct kernel reads a packed input (DPSNet's classify2, 32 -> 1, does) and writes
// planar, with a residual, over label chunks: 1, 4 and 12 output channels (one and two
// float4s an invocation).
TEST_F(GpuTest, Conv3dDirectReadsPackedInput) {
  const int depth = 5, in_c = 8, h = 7, w = 19;
  for (int out_c : {1, 4, 12}) {
    std::mt19937 rng(29);
    ConvLayer layer = make_layer(in_c, out_c, 27, false, true, rng, ops::ConvLayout::Direct);
    auto input = random_values(static_cast<size_t>(depth) * in_c * h * w, rng);
    auto residual = random_values(static_cast<size_t>(depth) * out_c * h * w, rng);
    auto expected = reference::conv3d(input.data(), depth, in_c, h, w, layer.weights.data(), out_c,
                                      reference_epilogue(layer, ops::Activation::ReLU, residual.data()));
    DeviceArray in = upload(pack4(input, depth, in_c, h, w)), res = upload(residual), out = poisoned(expected.size());
    ops::Conv3dArgs args{in.span(), out.span(), res.span(), depth, h, w, 2};
    args.input_layout = ops::ChannelLayout::Packed4;
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {in_c, out_c, ops::Activation::ReLU, true}, layer.device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  "direct conv3d, packed input, " + std::to_string(out_c) + " output channels"));
  }
}

// A split conv's per-label part (DPSNet's dres0): three maps added before the ReLU, for
// interior labels, label 0 and the last label, also when the labels are chunked over
// dispatches and when there are only two labels (no interior one).
TEST_F(GpuTest, Conv3dLabelMapsBeforeActivation) {
  struct Case {
    int depth, in_c, h, w, out_c, chunk;
  };
  for (const Case& c : {Case{6, 5, 7, 21, 12, 2}, Case{2, 8, 9, 11, 8, 0}, Case{5, 3, 4, 13, 20, 0}})
    for (const ops::ConvKernel& kernel : winograd_kernels(true))
      for (bool packed_out : {false, true}) {
        std::mt19937 rng(123);
        ConvLayer layer = make_layer(c.in_c, c.out_c, 27, false, true, rng, kernel);
        const size_t label = static_cast<size_t>(c.out_c) * c.h * c.w;
        auto input = random_values(static_cast<size_t>(c.depth) * c.in_c * c.h * c.w, rng);
        auto maps = random_values(3 * label, rng);
        auto expected = reference::conv3d(input.data(), c.depth, c.in_c, c.h, c.w, layer.weights.data(), c.out_c,
                                          reference_epilogue(layer, ops::Activation::None, nullptr));
        for (int d = 0; d < c.depth; ++d) {
          const int m = d == 0 ? 1 : d == c.depth - 1 ? 2 : 0;
          for (size_t i = 0; i < label; ++i)
            expected[d * label + i] = std::max(expected[d * label + i] + maps[m * label + i], 0.0f);
        }
        // The maps have the output's layout (DPSNet's dres0 packs both).
        DeviceArray in = upload(input), res = upload(packed_out ? pack4(maps, 3, c.out_c, c.h, c.w) : maps),
                    out = poisoned(expected.size());
        ops::Conv3dArgs args{in.span(), out.span(), res.span(), c.depth, c.h, c.w, c.chunk};
        if (packed_out) args.output_layout = ops::ChannelLayout::Packed4;
        run_ops([&](ops::OpContext& ctx) {
          ops::record_conv3d(ctx, {c.in_c, c.out_c, ops::Activation::ReLU, true, true}, layer.device(), args);
        });
        EXPECT_TRUE(matches_reference(download(out),
                                      packed_out ? pack4(expected, c.depth, c.out_c, c.h, c.w) : expected,
                                      "conv3d label maps, depth " + std::to_string(c.depth) +
                                          (packed_out ? ", packed" : ", planar") + kernel_label(kernel)));
      }
}

// A volume above lavapipe's 128 MiB binding limit: record_conv3d must split
// it into label chunks whose bindings fit.
TEST_F(GpuTest, Conv3dAboveBindingLimit) {
  std::mt19937 rng(5);
  const int depth = 100, c = 2, h = 360, w = 480;
  const size_t count = static_cast<size_t>(depth) * c * h * w;
  ASSERT_GT(count * 4, gpu().device().limits().maxStorageBufferRange);
  ConvLayer layer = make_layer(c, c, 27, false, true, rng);
  auto input = random_values(count, rng);
  auto expected = reference::conv3d(input.data(), depth, c, h, w, layer.weights.data(), c,
                                    reference_epilogue(layer, ops::Activation::ReLU, input.data()));
  DeviceArray in = upload(input);
  for (const ops::ConvKernel& kernel : kernels_to_test(true, true)) {
    std::mt19937 same_weights(5);
    const ConvLayer packed = make_layer(c, c, 27, false, true, same_weights, kernel);
    DeviceArray out = poisoned(count);
    ops::Conv3dArgs args{in.span(), out.span(), in.span(), depth, h, w};
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {c, c, ops::Activation::ReLU, true}, packed.device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  std::string("conv3d 2x100x360x480 (138 MB)") + kernel_label(kernel)));
  }
}

}  // namespace
}  // namespace vkdps::testing
