// Parity of every op's shader with its CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails.
#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <limits>

#include "gpu_test.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/image_input.hpp"
#include "ops/plane_sweep.hpp"
#include "ops/pooling.hpp"
#include "net/dpsnet_input.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

// Random conv parameters of one layer, uploaded in the shaders' packed layout.
struct ConvLayer {
  std::vector<float> weights, bias, scale, shift;
  DeviceArray packed_weights, packed_epilogue;
  ops::ConvLayout layout = ops::ConvLayout::Direct;
  ops::ConvWeights device() const { return {packed_weights.span(), packed_epilogue.span(), layout}; }
};

const char* layout_name(ops::ConvLayout layout) {
  return layout == ops::ConvLayout::Winograd2x2 ? " [winograd]" : " [direct]";
}

// The layouts a conv test runs with: always Direct, and the one the recorders would pick
// for the shape; `force_winograd` adds Winograd where the shape allows it but the choice
// is Direct (few output channels), so its masking is tested too.
std::vector<ops::ConvLayout> layouts_to_test(ops::ConvLayout chosen, bool winograd_possible) {
  std::vector<ops::ConvLayout> layouts{ops::ConvLayout::Direct};
  if (chosen != ops::ConvLayout::Direct || winograd_possible) layouts.push_back(ops::ConvLayout::Winograd2x2);
  return layouts;
}

ConvLayer make_layer(int in_c, int out_c, int taps, bool with_bias, bool with_bn, std::mt19937& rng,
                     ops::ConvLayout layout = ops::ConvLayout::Direct) {
  ConvLayer layer;
  float bound = 1.0f / std::sqrt(static_cast<float>(in_c * taps));
  layer.weights = random_values(static_cast<size_t>(out_c) * in_c * taps, rng, -bound, bound);
  if (with_bias) layer.bias = random_values(out_c, rng, -0.5f, 0.5f);
  if (with_bn) {
    layer.scale = random_values(out_c, rng, 0.5f, 1.5f);
    layer.shift = random_values(out_c, rng, -0.5f, 0.5f);
  }
  auto packed = ops::pack_conv(in_c, out_c, taps, layer.weights.data(), with_bias ? layer.bias.data() : nullptr,
                               with_bn ? layer.scale.data() : nullptr, with_bn ? layer.shift.data() : nullptr, layout);
  layer.layout = packed.layout;
  layer.packed_weights = upload(packed.weights);
  layer.packed_epilogue = upload(packed.epilogue);
  return layer;
}

reference::Epilogue reference_epilogue(const ConvLayer& layer, ops::Activation act, const float* residual) {
  reference::Epilogue e;
  e.bias = layer.bias.empty() ? nullptr : layer.bias.data();
  e.scale = layer.scale.empty() ? nullptr : layer.scale.data();
  e.shift = layer.shift.empty() ? nullptr : layer.shift.data();
  e.activation = act;
  e.residual = residual;
  return e;
}

// ---------------------------------------------------------------- conv2d

struct Conv2dCase {
  const char* name;
  int batch, in_c, h, w, out_c, kernel, stride, dilation, padding;
  ops::Activation activation;
  bool bias, bn, residual;
  int max_batch_per_dispatch;
};

class Conv2dTest : public GpuTest, public ::testing::WithParamInterface<Conv2dCase> {};

TEST_P(Conv2dTest, MatchesReference) {
  const auto& c = GetParam();
  const bool winograd_possible = c.kernel == 3 && c.stride == 1;
  for (ops::ConvLayout layout :
       layouts_to_test(ops::conv2d_layout(c.in_c, c.out_c, c.kernel, c.stride, c.dilation), winograd_possible)) {
    std::mt19937 rng(1234);
    ConvLayer layer = make_layer(c.in_c, c.out_c, c.kernel * c.kernel, c.bias, c.bn, rng, layout);
    const int oh = ops::conv_output_size(c.h, c.kernel, c.stride, c.dilation, c.padding);
    const int ow = ops::conv_output_size(c.w, c.kernel, c.stride, c.dilation, c.padding);
    auto input = random_values(static_cast<size_t>(c.batch) * c.in_c * c.h * c.w, rng);
    const size_t out_count = static_cast<size_t>(c.batch) * c.out_c * oh * ow;
    auto residual = random_values(out_count, rng);
    auto expected = reference::conv2d(input.data(), c.batch, c.in_c, c.h, c.w, layer.weights.data(), c.out_c, c.kernel,
                                      c.stride, c.dilation, c.padding,
                                      reference_epilogue(layer, c.activation, c.residual ? residual.data() : nullptr));

    DeviceArray in = upload(input), res = upload(residual), out = poisoned(out_count);
    ops::Conv2dShape shape{c.in_c, c.out_c, c.kernel, c.stride, c.dilation, c.padding, c.activation, c.residual};
    ops::Conv2dArgs args;
    args.input = in.span();
    args.output = out.span();
    args.residual = res.span();
    args.batch = c.batch;
    args.in_h = c.h;
    args.in_w = c.w;
    args.max_batch_per_dispatch = c.max_batch_per_dispatch;
    run_ops([&](ops::OpContext& ctx) { ops::record_conv2d(ctx, shape, layer.device(), args); });
    EXPECT_TRUE(matches_reference(download(out), expected, std::string("conv2d ") + c.name + layout_name(layout)));
  }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, Conv2dTest,
    ::testing::Values(
        Conv2dCase{"firstconv_3to32_s2_relu", 1, 3, 37, 45, 32, 3, 2, 1, 1, ops::Activation::ReLU, false, true, false,
                   0},
        Conv2dCase{"block_32_residual", 2, 32, 30, 41, 32, 3, 1, 1, 1, ops::Activation::None, false, true, true, 0},
        Conv2dCase{"downsample_1x1_s2", 1, 32, 25, 33, 64, 1, 2, 1, 0, ops::Activation::None, false, true, false, 0},
        Conv2dCase{"context_33to20_d4_leaky_bias", 3, 33, 17, 23, 20, 3, 1, 4, 4, ops::Activation::LeakyReLU, true,
                   false, false, 2},
        Conv2dCase{"dilation16_leaky", 1, 8, 40, 50, 12, 3, 1, 16, 16, ops::Activation::LeakyReLU, false, false, false,
                   0},
        Conv2dCase{"dilation2_bias_bn_residual", 2, 16, 19, 13, 9, 3, 1, 2, 2, ops::Activation::ReLU, true, true, true,
                   1},
        Conv2dCase{"lastconv_1x1_no_bias", 1, 128, 15, 21, 32, 1, 1, 1, 0, ops::Activation::None, false, false, false,
                   0},
        // Winograd-specific: each of DPSNet's dilations on maps that are no multiple of 2d (ragged
        // strips and tile rows), partial 8-channel blocks, batches split over dispatches,
        // maps smaller than one tile, and paddings other than the dilation.
        Conv2dCase{"wino_d1_odd_map", 2, 7, 9, 13, 11, 3, 1, 1, 1, ops::Activation::ReLU, true, true, true, 1},
        Conv2dCase{"wino_d1_pad0", 1, 5, 12, 23, 16, 3, 1, 1, 0, ops::Activation::None, true, false, false, 0},
        Conv2dCase{"wino_d1_wide", 1, 33, 21, 83, 24, 3, 1, 1, 1, ops::Activation::LeakyReLU, false, false, true, 0},
        Conv2dCase{"wino_d2", 3, 9, 15, 27, 13, 3, 1, 2, 2, ops::Activation::LeakyReLU, true, true, true, 2},
        Conv2dCase{"wino_d4", 1, 16, 23, 31, 8, 3, 1, 4, 4, ops::Activation::ReLU, false, true, false, 0},
        Conv2dCase{"wino_d8", 2, 6, 29, 43, 20, 3, 1, 8, 8, ops::Activation::LeakyReLU, true, false, true, 1},
        Conv2dCase{"wino_d16", 1, 12, 45, 83, 16, 3, 1, 16, 16, ops::Activation::LeakyReLU, false, true, true, 0},
        Conv2dCase{"wino_d16_tiny_map", 1, 4, 5, 7, 9, 3, 1, 16, 16, ops::Activation::None, true, false, true, 0},
        Conv2dCase{"wino_d2_pad1", 1, 8, 14, 18, 12, 3, 1, 2, 1, ops::Activation::ReLU, false, true, false, 0},
        Conv2dCase{"wino_1x1_map", 1, 10, 1, 1, 10, 3, 1, 1, 1, ops::Activation::None, true, false, false, 0},
        // At least 96 input channels and an even number of 8-channel output blocks: each
        // invocation computes two blocks (the second one partial here, and the pair split over
        // dispatches in the batch).
        Conv2dCase{"wino_block_pairs_d2", 3, 96, 9, 23, 12, 3, 1, 2, 2, ops::Activation::LeakyReLU, true, true, true,
                   2},
        Conv2dCase{"wino_block_pairs_d8", 1, 128, 17, 29, 32, 3, 1, 8, 8, ops::Activation::ReLU, false, true, false,
                   0}),
    [](const auto& info) { return std::string(info.param.name); });

// Two convs in one submission: the second reads what the first wrote, so
// this fails without the barrier the recorder derives between them.
TEST_F(GpuTest, ChainedConvsInOneSubmission) {
  std::mt19937 rng(7);
  const int c = 16, h = 23, w = 29;
  // In the layout the network packs such convs in (Winograd).
  const ops::ConvLayout layout = ops::conv2d_layout(c, c, 3, 1, 1);
  ConvLayer a = make_layer(c, c, 9, false, true, rng, layout), b = make_layer(c, c, 9, false, true, rng, layout);
  auto input = random_values(static_cast<size_t>(c) * h * w, rng);
  auto mid = reference::conv2d(input.data(), 1, c, h, w, a.weights.data(), c, 3, 1, 1, 1,
                               reference_epilogue(a, ops::Activation::ReLU, nullptr));
  auto expected = reference::conv2d(mid.data(), 1, c, h, w, b.weights.data(), c, 3, 1, 1, 1,
                                    reference_epilogue(b, ops::Activation::None, input.data()));
  DeviceArray in = upload(input), tmp = poisoned(mid.size()), out = poisoned(expected.size());
  run_ops([&](ops::OpContext& ctx) {
    ops::Conv2dArgs first{in.span(), tmp.span(), {}, 1, h, w};
    ops::record_conv2d(ctx, {c, c, 3, 1, 1, 1, ops::Activation::ReLU, false}, a.device(), first);
    ops::Conv2dArgs second{tmp.span(), out.span(), in.span(), 1, h, w};
    ops::record_conv2d(ctx, {c, c, 3, 1, 1, 1, ops::Activation::None, true}, b.device(), second);
  });
  EXPECT_TRUE(
      matches_reference(download(out), expected, std::string("conv2d chain (basic block)") + layout_name(layout)));
}

// Batch items at strides that leave gaps (so most items start off a 16-byte boundary),
// split over several dispatches, with the residual aliasing the output as the
// network's in-place accumulation does: out = conv(x) + out. The gaps must stay untouched.
TEST_F(GpuTest, Conv2dBatchStridesAndResidualAliasingOutput) {
  for (ops::ConvLayout layout : {ops::ConvLayout::Direct, ops::ConvLayout::Winograd2x2}) {
    std::mt19937 rng(31);
    const int batch = 3, in_c = 13, h = 11, w = 37, out_c = 20, dilation = 2;
    const size_t in_item = static_cast<size_t>(in_c) * h * w, out_item = static_cast<size_t>(out_c) * h * w;
    const size_t in_stride = in_item + 7, out_stride = out_item + 5;
    ConvLayer layer = make_layer(in_c, out_c, 9, true, true, rng, layout);
    auto input = random_values((batch - 1) * in_stride + in_item, rng);
    auto initial = random_values((batch - 1) * out_stride + out_item, rng);
    std::vector<float> dense_in, dense_res;
    for (int n = 0; n < batch; ++n) {
      dense_in.insert(dense_in.end(), input.begin() + n * in_stride, input.begin() + n * in_stride + in_item);
      dense_res.insert(dense_res.end(), initial.begin() + n * out_stride, initial.begin() + n * out_stride + out_item);
    }
    auto dense = reference::conv2d(dense_in.data(), batch, in_c, h, w, layer.weights.data(), out_c, 3, 1, dilation,
                                   dilation, reference_epilogue(layer, ops::Activation::LeakyReLU, dense_res.data()));
    std::vector<float> expected = initial;
    for (int n = 0; n < batch; ++n)
      std::copy(dense.begin() + n * out_item, dense.begin() + (n + 1) * out_item, expected.begin() + n * out_stride);

    DeviceArray in = upload(input), out = upload(initial);
    ops::Conv2dArgs args;
    args.input = in.span();
    args.output = out.span();
    args.residual = out.span();
    args.batch = batch;
    args.in_h = h;
    args.in_w = w;
    args.in_batch_stride = in_stride;
    args.out_batch_stride = out_stride;
    args.res_batch_stride = out_stride;
    args.max_batch_per_dispatch = 2;
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv2d(ctx, {in_c, out_c, 3, 1, dilation, dilation, ops::Activation::LeakyReLU, true}, layer.device(),
                         args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  std::string("conv2d batch strides, residual = output") + layout_name(layout)));
  }
}

// y = act(v + map) per element, the reference of a residual added before the activation;
// `v` is the conv's output with its epilogue but without the activation.
std::vector<float> add_then_activate(std::vector<float> v, const float* map, size_t map_count, ops::Activation act) {
  for (size_t i = 0; i < v.size(); ++i) {
    float x = v[i] + map[i % map_count];
    if (act == ops::Activation::ReLU) x = std::max(x, 0.0f);
    if (act == ops::Activation::LeakyReLU) x = x >= 0 ? x : 0.1f * x;
    v[i] = x;
  }
  return v;
}

// A split conv's per-label part (DPSNet's context layer 0): every batch item adds the
// same map before the activation. Maps of widths that take Winograd strips of 5, 4 and 3
// tiles, a partial 8-channel block, batches split over dispatches.
TEST_F(GpuTest, Conv2dSharedResidualBeforeActivation) {
  struct Case {
    int batch, in_c, h, w, out_c, dilation;
    ops::Activation act;
  };
  for (const Case& c :
       {Case{4, 1, 13, 83, 20, 1, ops::Activation::LeakyReLU}, Case{3, 2, 17, 13, 12, 1, ops::Activation::ReLU},
        Case{2, 3, 29, 43, 9, 8, ops::Activation::None}}) {
    std::mt19937 rng(77);
    ConvLayer layer = make_layer(c.in_c, c.out_c, 9, true, false, rng, ops::ConvLayout::Winograd2x2);
    const size_t item = static_cast<size_t>(c.out_c) * c.h * c.w;
    auto input = random_values(static_cast<size_t>(c.batch) * c.in_c * c.h * c.w, rng);
    auto map = random_values(item, rng);
    auto expected = add_then_activate(
        reference::conv2d(input.data(), c.batch, c.in_c, c.h, c.w, layer.weights.data(), c.out_c, 3, 1, c.dilation,
                          c.dilation, reference_epilogue(layer, ops::Activation::None, nullptr)),
        map.data(), item, c.act);
    DeviceArray in = upload(input), res = upload(map), out = poisoned(expected.size());
    ops::Conv2dArgs args;
    args.input = in.span();
    args.output = out.span();
    args.residual = res.span();
    args.residual_shared = true;
    args.batch = c.batch;
    args.in_h = c.h;
    args.in_w = c.w;
    args.max_batch_per_dispatch = 2;
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv2d(ctx, {c.in_c, c.out_c, 3, 1, c.dilation, c.dilation, c.act, true, true}, layer.device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  "conv2d shared residual before activation, w " + std::to_string(c.w)));
  }
}

// Planar [n][c][h][w] to Packed4 [n][c / 4][h][w][4].
std::vector<float> pack4(const std::vector<float>& planar, int batch, int c, int h, int w) {
  return ops::pack_channels4(planar, batch, c, static_cast<size_t>(h) * w);
}

// Every combination of planar and packed input and output, with a residual after the
// activation, and a shared one before it; batches split over dispatches.
TEST_F(GpuTest, Conv2dPackedChannelLayouts) {
  using L = ops::ChannelLayout;
  const int batch = 3, h = 11, w = 37, dilation = 2;
  // One 8-channel output block per invocation (12 -> 20), and two (96 -> 12, the second partial).
  for (auto [in_c, out_c] : {std::pair{12, 20}, std::pair{96, 12}})
    for (L in_layout : {L::Planar, L::Packed4})
      for (L out_layout : {L::Planar, L::Packed4})
        for (bool before : {false, true}) {
          std::mt19937 rng(41);
          ConvLayer layer = make_layer(in_c, out_c, 9, true, true, rng, ops::ConvLayout::Winograd2x2);
          const size_t item = static_cast<size_t>(out_c) * h * w;
          auto input = random_values(static_cast<size_t>(batch) * in_c * h * w, rng);
          auto residual = random_values(before ? item : batch * item, rng);
          std::vector<float> expected;
          if (before) {
            expected = add_then_activate(
                reference::conv2d(input.data(), batch, in_c, h, w, layer.weights.data(), out_c, 3, 1, dilation,
                                  dilation, reference_epilogue(layer, ops::Activation::None, nullptr)),
                residual.data(), item, ops::Activation::ReLU);
          } else {
            expected = reference::conv2d(input.data(), batch, in_c, h, w, layer.weights.data(), out_c, 3, 1, dilation,
                                         dilation, reference_epilogue(layer, ops::Activation::ReLU, residual.data()));
          }
          const bool packed_out = out_layout == L::Packed4;
          DeviceArray in = upload(in_layout == L::Packed4 ? pack4(input, batch, in_c, h, w) : input);
          DeviceArray res = upload(packed_out ? pack4(residual, before ? 1 : batch, out_c, h, w) : residual);
          DeviceArray out = poisoned(expected.size());
          ops::Conv2dArgs args;
          args.input = in.span();
          args.output = out.span();
          args.residual = res.span();
          args.residual_shared = before;
          args.batch = batch;
          args.in_h = h;
          args.in_w = w;
          args.max_batch_per_dispatch = 2;
          args.input_layout = in_layout;
          args.output_layout = out_layout;
          run_ops([&](ops::OpContext& ctx) {
            ops::record_conv2d(ctx, {in_c, out_c, 3, 1, dilation, dilation, ops::Activation::ReLU, true, before},
                               layer.device(), args);
          });
          EXPECT_TRUE(matches_reference(download(out), packed_out ? pack4(expected, batch, out_c, h, w) : expected,
                                        std::string("conv2d ") + std::to_string(in_c) + "->" + std::to_string(out_c) +
                                            " in " + (in_layout == L::Packed4 ? "packed" : "planar") + ", out " +
                                            (packed_out ? "packed" : "planar") +
                                            (before ? ", residual before" : ", residual after")));
        }
}

TEST_F(GpuTest, ResidualBeforeActivationNeedsWinogradWeights) {
  std::mt19937 rng(5);
  ConvLayer layer = make_layer(4, 8, 9, false, false, rng, ops::ConvLayout::Direct);
  DeviceArray in = upload(random_values(4 * 6 * 6, rng)), out = poisoned(8 * 6 * 6);
  ops::Conv2dArgs args{in.span(), out.span(), in.span(), 1, 6, 6};
  EXPECT_THROW(run_ops([&](ops::OpContext& ctx) {
                 ops::record_conv2d(ctx, {4, 8, 3, 1, 1, 1, ops::Activation::ReLU, true, true}, layer.device(), args);
               }),
               Error);
}

// ---------------------------------------------------------------- conv3d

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
  for (ops::ConvLayout layout : layouts_to_test(ops::conv3d_layout(c.in_c, c.out_c), true)) {
    std::mt19937 rng(99);
    ConvLayer layer = make_layer(c.in_c, c.out_c, 27, false, c.bn, rng, layout);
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
    EXPECT_TRUE(matches_reference(download(out), expected, std::string("conv3d ") + c.name + layout_name(layout)));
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
  for (ops::ConvLayout layout : {ops::ConvLayout::Direct, ops::ConvLayout::Winograd2x2}) {
    std::mt19937 rng(17);
    const int depth = 5, in_c = 6, out_c = 4, h = 7, w = 19;
    ConvLayer layer = make_layer(in_c, out_c, 27, false, true, rng, layout);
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
        matches_reference(download(out), expected, std::string("conv3d residual = output") + layout_name(layout)));
  }
}

// Packed and planar labels in every combination, with a residual after the activation,
// over label chunks with their halo labels.
TEST_F(GpuTest, Conv3dPackedChannelLayouts) {
  using L = ops::ChannelLayout;
  const int depth = 5, in_c = 8, h = 7, w = 19, out_c = 12;
  for (L in_layout : {L::Planar, L::Packed4})
    for (L out_layout : {L::Planar, L::Packed4}) {
      std::mt19937 rng(17);
      ConvLayer layer = make_layer(in_c, out_c, 27, false, true, rng, ops::ConvLayout::Winograd2x2);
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
                                        ", out " + (packed_out ? "packed" : "planar")));
    }
}

// A split conv's per-label part (DPSNet's dres0): three maps added before the ReLU, for
// interior labels, label 0 and the last label, also when the labels are chunked over
// dispatches and when there are only two labels (no interior one).
TEST_F(GpuTest, Conv3dLabelMapsBeforeActivation) {
  struct Case {
    int depth, in_c, h, w, out_c, chunk;
  };
  for (const Case& c : {Case{6, 5, 7, 21, 12, 2}, Case{2, 8, 9, 11, 8, 0}, Case{5, 3, 4, 13, 20, 0}}) {
    std::mt19937 rng(123);
    ConvLayer layer = make_layer(c.in_c, c.out_c, 27, false, true, rng, ops::ConvLayout::Winograd2x2);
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
    DeviceArray in = upload(input), res = upload(maps), out = poisoned(expected.size());
    ops::Conv3dArgs args{in.span(), out.span(), res.span(), c.depth, c.h, c.w, c.chunk};
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {c.in_c, c.out_c, ops::Activation::ReLU, true, true}, layer.device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected, "conv3d label maps, depth " + std::to_string(c.depth)));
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
  std::mt19937 rng_copy(5);
  ConvLayer winograd = make_layer(c, c, 27, false, true, rng_copy, ops::ConvLayout::Winograd2x2);
  auto input = random_values(count, rng);
  auto expected = reference::conv3d(input.data(), depth, c, h, w, layer.weights.data(), c,
                                    reference_epilogue(layer, ops::Activation::ReLU, input.data()));
  DeviceArray in = upload(input);
  for (const ConvLayer* l : {&layer, &winograd}) {
    DeviceArray out = poisoned(count);
    ops::Conv3dArgs args{in.span(), out.span(), in.span(), depth, h, w};
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv3d(ctx, {c, c, ops::Activation::ReLU, true}, l->device(), args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  std::string("conv3d 2x100x360x480 (138 MB)") + layout_name(l->layout)));
  }
}

// ---------------------------------------------------------------- pooling / upsampling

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

struct UpsampleCase {
  int c, h, w, oh, ow;
};

class UpsampleTest : public GpuTest, public ::testing::WithParamInterface<UpsampleCase> {};

TEST_P(UpsampleTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(4);
  auto input = random_values(static_cast<size_t>(c.c) * c.h * c.w, rng);
  auto expected = reference::upsample_bilinear(input.data(), c.c, c.h, c.w, c.oh, c.ow);
  DeviceArray in = upload(input), out = poisoned(expected.size());
  run_ops([&](ops::OpContext& ctx) {
    ops::record_upsample_bilinear(ctx, in.span(), out.span(), c.c, c.h, c.w, c.oh, c.ow);
  });
  EXPECT_TRUE(matches_reference(download(out), expected,
                                "upsample " + std::to_string(c.h) + "x" + std::to_string(c.w) + " -> " +
                                    std::to_string(c.oh) + "x" + std::to_string(c.ow)));
}

INSTANTIATE_TEST_SUITE_P(Shapes, UpsampleTest,
                         ::testing::Values(UpsampleCase{4, 3, 5, 30, 41}, UpsampleCase{32, 1, 1, 15, 20},
                                           UpsampleCase{3, 9, 11, 36, 44}, UpsampleCase{2, 13, 7, 5, 3},
                                           UpsampleCase{5, 8, 8, 8, 8}));

// ---------------------------------------------------------------- plane sweep

struct Pose {
  std::array<double, 9> R;
  std::array<double, 3> t;
};

Pose rotation_xyz(double ax, double ay, double az, std::array<double, 3> t) {
  Eigen::Matrix3d r =
      (Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Pose p;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) p.R[i * 3 + j] = r(i, j);
  p.t = t;
  return p;
}

std::array<double, 9> intrinsics(int h, int w) {
  return {0.9 * w, 0, (w - 1) / 2.0 + 0.3, 0, 0.9 * w, (h - 1) / 2.0 - 0.2, 0, 0, 1};
}

// A source camera other than the reference's: longer focal lengths (unequal in
// x and y) and a principal point some pixels away.
std::array<double, 9> source_intrinsics(int h, int w) {
  return {1.1 * w, 0, (w - 1) / 2.0 - 2.5, 0, 1.07 * w, (h - 1) / 2.0 + 1.5, 0, 0, 1};
}

// Smooth random map: a sum of low-frequency sinusoids, so bilinear sampling is well conditioned.
std::vector<float> smooth_map(int c, int h, int w, std::mt19937& rng) {
  std::uniform_real_distribution<float> dist(0.0f, 1.0f);
  std::vector<float> map(static_cast<size_t>(c) * h * w);
  for (int ch = 0; ch < c; ++ch) {
    float fx = 0.05f + 0.2f * dist(rng), fy = 0.05f + 0.2f * dist(rng), phase = 6.28f * dist(rng);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        map[(static_cast<size_t>(ch) * h + y) * w + x] =
            std::sin(fx * x + phase) * std::cos(fy * y - phase) + 0.3f * std::sin(0.7f * (fx + fy) * (x + y));
  }
  return map;
}

struct SweepCase {
  const char* name;
  int c, h, w, labels;
  float min_depth;
  double ax, ay, az, tx, ty, tz;
  int max_labels_per_dispatch;
  bool same_camera;  // the source shares the reference's intrinsics
};

class PlaneSweepTest : public GpuTest, public ::testing::WithParamInterface<SweepCase> {};

TEST_P(PlaneSweepTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(11);
  auto ref = random_values(static_cast<size_t>(c.c) * c.h * c.w, rng);
  auto src = smooth_map(c.c, c.h, c.w, rng);
  auto K_ref = intrinsics(c.h, c.w);
  auto K_src = c.same_camera ? K_ref : source_intrinsics(c.h, c.w);
  Pose pose = rotation_xyz(c.ax, c.ay, c.az, {c.tx, c.ty, c.tz});
  auto expected = reference::plane_sweep(ref.data(), c.c, src.data(), c.c, c.h, c.w, c.labels, c.min_depth, K_ref,
                                         K_src, pose.R, pose.t);
  DeviceArray r = upload(ref), s = upload(src), out = poisoned(expected.size());
  ops::PlaneSweepArgs args;
  args.reference = r.span();
  args.source = s.span();
  args.output = out.span();
  args.c_ref = args.c_src = c.c;
  args.h = c.h;
  args.w = c.w;
  args.labels = c.labels;
  args.min_depth = c.min_depth;
  args.first_label = 0;
  args.label_count = c.labels;
  args.geometry = ops::plane_sweep_geometry(K_ref, K_src, pose.R, pose.t);
  args.max_labels_per_dispatch = c.max_labels_per_dispatch;
  run_ops([&](ops::OpContext& ctx) { ops::record_plane_sweep(ctx, args); });
  EXPECT_TRUE(matches_reference(download(out), expected, std::string("plane sweep ") + c.name));
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, PlaneSweepTest,
    ::testing::Values(
        SweepCase{"32ch_31x41_L16", 32, 31, 41, 16, 0.5f, 0.03, -0.05, 0.02, 0.2, -0.05, 0.03, 0, false},
        SweepCase{"32ch_31x41_L16_same_camera", 32, 31, 41, 16, 0.5f, 0.03, -0.05, 0.02, 0.2, -0.05, 0.03, 0, true},
        SweepCase{"8ch_60x80_L64_chunked", 8, 60, 80, 64, 0.5f, -0.02, 0.04, 0.01, -0.15, 0.1, -0.1, 5, false},
        SweepCase{"3ch_17x23_L7_behind_camera", 3, 17, 23, 7, 0.2f, 0.4, 0.6, 0.1, 0.8, 0.5, -1.5, 0, false}),
    [](const auto& info) { return std::string(info.param.name); });

// The warp against OpenCV: for one label, the warped source channel must equal
// cv::warpPerspective with that plane's homography (WARP_INVERSE_MAP) wherever
// both sample inside the map. The homography is built here from the cameras
// alone, not from ops::plane_sweep_geometry: for the plane z = d of the
// reference camera, H = K_src (R + t n^T / d) K_ref^-1 with n = (0, 0, 1). The
// two views have different intrinsics. OpenCV interpolates with 5-bit
// fixed-point weights, hence the looser tolerance.
TEST_F(GpuTest, PlaneSweepMatchesOpenCvWarpPerspective) {
  std::mt19937 rng(21);
  const int h = 45, w = 61, labels = 12, label = 5;
  const float min_depth = 0.5f;
  auto src = smooth_map(1, h, w, rng);
  const auto K_ref = intrinsics(h, w), K_src = source_intrinsics(h, w);
  Pose pose = rotation_xyz(0.02, -0.03, 0.015, {0.12, -0.04, 0.05});
  DeviceArray s = upload(src), out = poisoned(static_cast<size_t>(labels) * h * w);
  ops::PlaneSweepArgs args;
  args.reference = s.span();
  args.source = s.span();
  args.output = out.span();
  args.c_ref = 0;
  args.c_src = 1;
  args.h = h;
  args.w = w;
  args.labels = labels;
  args.min_depth = min_depth;
  args.label_count = labels;
  args.geometry = ops::plane_sweep_geometry(K_ref, K_src, pose.R, pose.t);
  run_ops([&](ops::OpContext& ctx) { ops::record_plane_sweep(ctx, args); });
  auto volume = download(out);

  const double depth = labels * static_cast<double>(min_depth) / (label + 1e-16);
  const cv::Matx33d k_ref(K_ref.data()), k_src(K_src.data()), R(pose.R.data());
  const cv::Vec3d t(pose.t[0], pose.t[1], pose.t[2]), n(0, 0, 1);
  const cv::Matx33d H = k_src * (R + t * n.t() * (1.0 / depth)) * k_ref.inv();
  cv::Mat source(h, w, CV_32F, src.data()), warped;
  cv::warpPerspective(source, warped, cv::Mat(H), source.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                      cv::BORDER_CONSTANT, 0);
  int compared = 0;
  double max_err = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      cv::Vec3d p = H * cv::Vec3d(x, y, 1);
      double u = p[0] / p[2], v = p[1] / p[2];
      if (p[2] <= 1e-3 || u < 1 || u > w - 2 || v < 1 || v > h - 2) continue;  // both valid, away from the border
      max_err = std::max<double>(max_err, std::fabs(volume[label * h * w + y * w + x] - warped.at<float>(y, x)));
      ++compared;
    }
  std::printf("[error] plane sweep vs cv::warpPerspective: max %.3g over %d pixels\n", max_err, compared);
  EXPECT_GT(compared, h * w / 2);
  EXPECT_LT(max_err, 2e-2);
}

// ---------------------------------------------------------------- depth regression

struct RegressionCase {
  int labels, h, w, oh, ow;
  float min_depth, cost_offset, cost_scale;
  bool peak = false;
};

class DepthRegressionTest : public GpuTest, public ::testing::WithParamInterface<RegressionCase> {};

TEST_P(DepthRegressionTest, MatchesReference) {
  const auto& c = GetParam();
  std::mt19937 rng(8);
  auto cost = random_values(static_cast<size_t>(c.labels) * c.h * c.w, rng, c.cost_offset - c.cost_scale,
                            c.cost_offset + c.cost_scale);
  std::vector<float> expected_confidence;
  auto expected = reference::depth_regression(cost.data(), c.labels, c.h, c.w, c.oh, c.ow, c.min_depth, 1.0f,
                                              &expected_confidence, c.peak);
  DeviceArray in = upload(cost), out = poisoned(expected.size()), confidence = poisoned(expected.size());
  ops::DepthRegressionArgs args{in.span(), out.span(), c.labels, c.h, c.w, c.oh, c.ow, c.min_depth};
  args.confidence = confidence.span();
  args.peak = c.peak;
  run_ops([&](ops::OpContext& ctx) { ops::record_depth_regression(ctx, args); });
  const std::string shape = "L" + std::to_string(c.labels) + " " + std::to_string(c.h) + "x" + std::to_string(c.w) +
                            " -> " + std::to_string(c.oh) + "x" + std::to_string(c.ow);
  EXPECT_TRUE(matches_reference(download(out), expected, "depth regression " + shape));
  EXPECT_TRUE(matches_reference(download(confidence), expected_confidence, "confidence " + shape));
  for (float v : expected_confidence) ASSERT_TRUE(v > 0 && v <= 1.0f + 1e-6f) << v;
}

// A cost quadratic in the label: the parabola through the best label and its
// neighbours finds the true, sub-label, minimum; the soft-argmin of so sharp a
// softmax stays near the best label.
TEST_F(GpuTest, DepthRegressionPeakRefinesBetweenLabels) {
  const int labels = 32, h = 2, w = 3;
  const size_t plane = h * w;
  const double truth = 10.3;
  std::vector<float> cost(labels * plane);
  for (int l = 0; l < labels; ++l)
    for (size_t i = 0; i < plane; ++i) cost[l * plane + i] = static_cast<float>(-20 * (l - truth) * (l - truth));
  DeviceArray in = upload(cost), peak = poisoned(plane), soft = poisoned(plane);
  ops::DepthRegressionArgs args{in.span(), peak.span(), labels, h, w, h, w, 0.5f};
  args.peak = true;
  ops::DepthRegressionArgs soft_args{in.span(), soft.span(), labels, h, w, h, w, 0.5f};
  run_ops([&](ops::OpContext& ctx) {
    ops::record_depth_regression(ctx, args);
    ops::record_depth_regression(ctx, soft_args);
  });
  const float expected = static_cast<float>(labels * 0.5 / truth);
  for (float d : download(peak)) EXPECT_NEAR(d, expected, 1e-4f);
  for (float d : download(soft)) EXPECT_GT(std::abs(d - expected), 1e-2f);
}

// A distribution peaked on one label puts nearly all its mass in the four
// labels around it; a flat one puts 4/L there.
TEST_F(GpuTest, DepthRegressionConfidenceOfPeakedAndFlatCosts) {
  const int labels = 32, h = 4, w = 4;
  const size_t plane = h * w;
  std::vector<float> cost(labels * plane, 0.0f);
  for (size_t i = 0; i < plane / 2; ++i) cost[10 * plane + i] = 40.0f;  // peaked at label 10
  DeviceArray in = upload(cost), out = poisoned(plane), confidence = poisoned(plane);
  ops::DepthRegressionArgs args{in.span(), out.span(), labels, h, w, h, w, 0.5f};
  args.confidence = confidence.span();
  run_ops([&](ops::OpContext& ctx) { ops::record_depth_regression(ctx, args); });
  const auto got = download(confidence);
  for (size_t i = 0; i < plane; ++i) {
    if (i < plane / 2)
      EXPECT_GT(got[i], 0.999f) << i;
    else
      EXPECT_NEAR(got[i], 4.0f / labels, 1e-5f) << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, DepthRegressionTest,
                         ::testing::Values(RegressionCase{16, 9, 13, 36, 52, 0.5f, 0.0f, 3.0f},
                                           RegressionCase{7, 10, 10, 10, 10, 0.25f, 0.0f, 1.0f},
                                           RegressionCase{64, 30, 40, 120, 160, 0.5f, 0.0f, 5.0f},
                                           // Costs near 1000: exp overflows unless the max is subtracted.
                                           RegressionCase{24, 11, 5, 43, 21, 0.5f, 1000.0f, 4.0f},
                                           // The classic method's parabola-refined peak.
                                           RegressionCase{16, 9, 13, 36, 52, 0.5f, 0.0f, 3.0f, true},
                                           RegressionCase{64, 30, 40, 60, 80, 0.5f, 0.0f, 20.0f, true}));

// ---------------------------------------------------------------- copy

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

// ---------------------------------------------------------------- image input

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

// More workgroups along x than maxComputeWorkGroupCount[0]: the recorder must
// split the dispatch (vkCmdDispatchBase) and cover every element.
TEST_F(GpuTest, DispatchAboveWorkgroupCountLimitIsSplit) {
  const size_t count = (static_cast<size_t>(gpu().device().limits().maxComputeWorkGroupCount[0]) + 100) * 64;
  std::vector<float> src(count);
  for (size_t i = 0; i < count; ++i) src[i] = static_cast<float>(i % 1000003);
  DeviceArray s = upload(src), d = poisoned(count);
  run_ops([&](ops::OpContext& ctx) { ops::record_copy_strided(ctx, s.span(), d.span(), count, 1, 0, 0); });
  EXPECT_TRUE(matches_reference(download(d), src, "copy above the workgroup-count limit", 0.0));
}

}  // namespace
}  // namespace vkdps::testing
