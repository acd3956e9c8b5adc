// Parity of conv2d.comp and conv2d_winograd.comp with their CPU reference, on random inputs and
// shapes that are odd or not multiples of the workgroup tile; outputs are
// poisoned with NaN first so an unwritten element fails.
#include <algorithm>

#include "conv_test_util.hpp"
#include "ops/conv_kernels.hpp"
#include "ops/conv2d.hpp"
#include "reference/reference_ops.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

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
  for (const ops::ConvKernel& kernel : kernels_to_test(winograd_possible, false)) {
    std::mt19937 rng(1234);
    ConvLayer layer = make_layer(c.in_c, c.out_c, c.kernel * c.kernel, c.bias, c.bn, rng, kernel);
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
    ops::Conv2dArgs args{in.span(), out.span(), res.span(), c.batch, c.h, c.w};
    args.max_batch_per_dispatch = c.max_batch_per_dispatch;
    run_ops([&](ops::OpContext& ctx) { ops::record_conv2d(ctx, shape, layer.device(), args); });
    EXPECT_TRUE(matches_reference(download(out), expected, std::string("conv2d ") + c.name + kernel_label(kernel)));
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
  // In the kernel the network runs such convs with on this device (Winograd).
  const ops::ConvKernel kernel = ops::default_conv_kernel({c, c, 3, 1, 1, false}, ops::conv_device(gpu().device()));
  ConvLayer a = make_layer(c, c, 9, false, true, rng, kernel), b = make_layer(c, c, 9, false, true, rng, kernel);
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
      matches_reference(download(out), expected, std::string("conv2d chain (basic block)") + kernel_label(kernel)));
}

// Batch items at strides that leave gaps (so most items start off a 16-byte boundary),
// split over several dispatches, with the residual aliasing the output as the
// network's in-place accumulation does: out = conv(x) + out. The gaps must stay untouched.
TEST_F(GpuTest, Conv2dBatchStridesAndResidualAliasingOutput) {
  for (const ops::ConvKernel& kernel : kernels_to_test(true, false)) {
    std::mt19937 rng(31);
    const int batch = 3, in_c = 13, h = 11, w = 37, out_c = 20, dilation = 2;
    const size_t in_item = static_cast<size_t>(in_c) * h * w, out_item = static_cast<size_t>(out_c) * h * w;
    const size_t in_stride = in_item + 7, out_stride = out_item + 5;
    ConvLayer layer = make_layer(in_c, out_c, 9, true, true, rng, kernel);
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
    ops::Conv2dArgs args{in.span(), out.span(), out.span(), batch, h, w, in_stride, out_stride, out_stride};
    args.max_batch_per_dispatch = 2;
    run_ops([&](ops::OpContext& ctx) {
      ops::record_conv2d(ctx, {in_c, out_c, 3, 1, dilation, dilation, ops::Activation::LeakyReLU, true}, layer.device(),
                         args);
    });
    EXPECT_TRUE(matches_reference(download(out), expected,
                                  std::string("conv2d batch strides, residual = output") + kernel_label(kernel)));
  }
}

// A split conv's per-label part (DPSNet's context layer 0, 1 input channel, which CPU devices
// run direct): every batch item adds the same map before the activation. Maps of widths that
// take Winograd strips of 5, 4 and 3 tiles, a partial 8-channel block, batches split over
// dispatches; in the direct kernel and the Winograd ones.
TEST_F(GpuTest, Conv2dSharedResidualBeforeActivation) {
  struct Case {
    int batch, in_c, h, w, out_c, dilation;
    ops::Activation act;
  };
  for (const Case& c :
       {Case{4, 1, 13, 83, 20, 1, ops::Activation::LeakyReLU}, Case{3, 2, 17, 13, 12, 1, ops::Activation::ReLU},
        Case{2, 3, 29, 43, 9, 8, ops::Activation::None}})
    for (const ops::ConvKernel& kernel : kernels_to_test(true, false)) {
      std::mt19937 rng(77);
      ConvLayer layer = make_layer(c.in_c, c.out_c, 9, true, false, rng, kernel);
      const size_t item = static_cast<size_t>(c.out_c) * c.h * c.w;
      auto input = random_values(static_cast<size_t>(c.batch) * c.in_c * c.h * c.w, rng);
      auto map = random_values(item, rng);
      auto expected = reference::add_then_activate(
          reference::conv2d(input.data(), c.batch, c.in_c, c.h, c.w, layer.weights.data(), c.out_c, 3, 1, c.dilation,
                            c.dilation, reference_epilogue(layer, ops::Activation::None, nullptr)),
          map.data(), item, c.act);
      DeviceArray in = upload(input), res = upload(map), out = poisoned(expected.size());
      ops::Conv2dArgs args{in.span(), out.span(), res.span(), c.batch, c.h, c.w};
      args.residual_shared = true;
      args.max_batch_per_dispatch = 2;
      run_ops([&](ops::OpContext& ctx) {
        ops::record_conv2d(ctx, {c.in_c, c.out_c, 3, 1, c.dilation, c.dilation, c.act, true, true}, layer.device(),
                           args);
      });
      EXPECT_TRUE(matches_reference(
          download(out), expected,
          "conv2d shared residual before activation, w " + std::to_string(c.w) + kernel_label(kernel)));
    }
}

// Every combination of planar and packed input and output, with a residual after the
// activation, and a shared one before it; batches split over dispatches. In every kernel: a
// 3x3 dilated conv in each kernel, and the direct kernel's strided 3x3 and 1x1 convs.
TEST_F(GpuTest, Conv2dPackedChannelLayouts) {
  using L = ops::ChannelLayout;
  struct Geometry {
    int kernel, stride, dilation, padding;
  };
  const int batch = 3, h = 11, w = 37;
  for (Geometry g : {Geometry{3, 1, 2, 2}, Geometry{3, 2, 1, 1}, Geometry{1, 2, 1, 0}, Geometry{1, 1, 1, 0}}) {
    const bool winograd = g.kernel == 3 && g.stride == 1;
    std::vector<ops::ConvKernel> kernels = {ops::ConvLayout::Direct};
    if (winograd)
      for (const ops::ConvKernel& kernel : winograd_kernels(false)) kernels.push_back(kernel);
    // One 8-channel output block per invocation (12 -> 20), and two (96 -> 12, the second
    // partial), which only the Winograd kernels treat apart.
    std::vector<std::pair<int, int>> channels = {{12, 20}};
    if (winograd) channels.push_back({96, 12});
    for (auto [in_c, out_c] : channels)
      for (L in_layout : {L::Planar, L::Packed4})
        for (L out_layout : {L::Planar, L::Packed4})
          for (bool before : {false, true})
            for (const ops::ConvKernel& kernel : kernels) {
              std::mt19937 rng(41);
              ConvLayer layer = make_layer(in_c, out_c, g.kernel * g.kernel, true, true, rng, kernel);
              const int oh = ops::conv_output_size(h, g.kernel, g.stride, g.dilation, g.padding);
              const int ow = ops::conv_output_size(w, g.kernel, g.stride, g.dilation, g.padding);
              const size_t item = static_cast<size_t>(out_c) * oh * ow;
              auto input = random_values(static_cast<size_t>(batch) * in_c * h * w, rng);
              auto residual = random_values(before ? item : batch * item, rng);
              auto conv = [&](const float* res, ops::Activation act) {
                return reference::conv2d(input.data(), batch, in_c, h, w, layer.weights.data(), out_c, g.kernel,
                                         g.stride, g.dilation, g.padding, reference_epilogue(layer, act, res));
              };
              auto expected = before ? reference::add_then_activate(conv(nullptr, ops::Activation::None),
                                                                    residual.data(), item, ops::Activation::ReLU)
                                     : conv(residual.data(), ops::Activation::ReLU);
              const bool packed_out = out_layout == L::Packed4;
              DeviceArray in = upload(in_layout == L::Packed4 ? pack4(input, batch, in_c, h, w) : input);
              DeviceArray res = upload(packed_out ? pack4(residual, before ? 1 : batch, out_c, oh, ow) : residual);
              DeviceArray out = poisoned(expected.size());
              ops::Conv2dArgs args{in.span(), out.span(), res.span(), batch, h, w};
              args.residual_shared = before;
              args.max_batch_per_dispatch = 2;
              args.input_layout = in_layout;
              args.output_layout = out_layout;
              run_ops([&](ops::OpContext& ctx) {
                ops::record_conv2d(
                    ctx, {in_c, out_c, g.kernel, g.stride, g.dilation, g.padding, ops::Activation::ReLU, true, before},
                    layer.device(), args);
              });
              EXPECT_TRUE(matches_reference(
                  download(out), packed_out ? pack4(expected, batch, out_c, oh, ow) : expected,
                  std::string("conv2d k") + std::to_string(g.kernel) + " s" + std::to_string(g.stride) + " " +
                      std::to_string(in_c) + "->" + std::to_string(out_c) + " in " +
                      (in_layout == L::Packed4 ? "packed" : "planar") + ", out " + (packed_out ? "packed" : "planar") +
                      (before ? ", residual before" : ", residual after") + kernel_label(kernel)));
            }
  }
}

TEST_F(GpuTest, ResidualBeforeActivationNeedsAResidual) {
  std::mt19937 rng(5);
  ConvLayer layer = make_layer(4, 8, 9, false, false, rng, ops::ConvLayout::Direct);
  DeviceArray in = upload(random_values(4 * 6 * 6, rng)), out = poisoned(8 * 6 * 6);
  ops::Conv2dArgs args{in.span(), out.span(), {}, 1, 6, 6};
  EXPECT_THROW(run_ops([&](ops::OpContext& ctx) {
                 ops::record_conv2d(ctx, {4, 8, 3, 1, 1, 1, ops::Activation::ReLU, false, true}, layer.device(), args);
               }),
               Error);
}

}  // namespace
}  // namespace vkdps::testing
