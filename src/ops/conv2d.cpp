#include "ops/conv2d.hpp"

#include <algorithm>
#include <string>

#include "ops/conv_kernels.hpp"
#include "ops/winograd_oc_lanes.hpp"
#include "shaders/conv2d.hpp"
#include "shaders/conv2d_winograd.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {

// Both shaders include conv2d_params.glsl: one Params fills either.
static_assert(shaders::conv2d::params_layout == shaders::conv2d_winograd::params_layout);

namespace {

// A conv's output size and, in floats, one batch item of its input and output and the
// distances between items.
struct Conv2dGeometry {
  int out_h = 0, out_w = 0;
  size_t in_item = 0, out_item = 0;
  size_t in_stride = 0, out_stride = 0, res_stride = 0;
  bool packed_in = false, packed_out = false;
  int32_t residual_mode = 0;  // 0 none, 1 after the activation, 2 before it
};

// Throws InvalidArgument for a kernel other than 1 or 3, an input too small for it, or a
// residual before the activation without a residual.
Conv2dGeometry conv2d_geometry(const Conv2dShape& shape, const Conv2dArgs& args) {
  if (shape.kernel != 1 && shape.kernel != 3)
    throw Error(ErrorCode::InvalidArgument, "conv2d supports kernel 1 or 3, got " + std::to_string(shape.kernel));
  Conv2dGeometry g;
  g.out_h = conv_output_size(args.in_h, shape.kernel, shape.stride, shape.dilation, shape.padding);
  g.out_w = conv_output_size(args.in_w, shape.kernel, shape.stride, shape.dilation, shape.padding);
  if (g.out_h <= 0 || g.out_w <= 0)
    throw Error(ErrorCode::InvalidArgument,
                "conv2d input " + std::to_string(args.in_h) + "x" + std::to_string(args.in_w) + " is too small");
  g.in_item = static_cast<size_t>(shape.in_channels) * args.in_h * args.in_w;
  g.out_item = static_cast<size_t>(shape.out_channels) * g.out_h * g.out_w;
  g.in_stride = args.in_batch_stride ? args.in_batch_stride : g.in_item;
  g.out_stride = args.out_batch_stride ? args.out_batch_stride : g.out_item;
  g.res_stride = args.residual_shared ? 0 : args.res_batch_stride ? args.res_batch_stride : g.out_item;
  g.packed_in = args.input_layout == ChannelLayout::Packed4;
  g.packed_out = args.output_layout == ChannelLayout::Packed4;
  if (shape.residual_before_activation && !shape.residual)
    throw Error(ErrorCode::InvalidArgument, "conv2d: a residual before the activation needs a residual");
  g.residual_mode = !shape.residual ? 0 : shape.residual_before_activation ? 2 : 1;
  return g;
}

// Weights in an oc-lanes layout: the conv runs in winograd_oc_lanes.comp, batch items as its items.
void record_conv2d_oc_lanes(OpContext& ctx, const Conv2dShape& shape, const ConvWeights& weights,
                            const Conv2dArgs& args, const Conv2dGeometry& g) {
  if (shape.kernel != 3 || shape.stride != 1)
    throw Error(ErrorCode::InvalidArgument, "conv2d: Winograd weights need a 3x3 stride-1 conv");
  record_winograd_oc_lanes(
      ctx, {shape.in_channels, shape.out_channels, shape.dilation, shape.padding, 1, shape.activation, g.residual_mode},
      weights,
      {.input = args.input,
       .output = args.output,
       .residual = args.residual,
       .items = args.batch,
       .in_h = args.in_h,
       .in_w = args.in_w,
       .in_item_stride = g.in_stride,
       .out_item_stride = g.out_stride,
       .res_item_stride = g.res_stride,
       .packed_in = g.packed_in,
       .packed_out = g.packed_out,
       .max_items_per_dispatch = args.max_batch_per_dispatch});
}

// Throws InvalidArgument where the direct or pixel-lane Winograd kernel cannot run the conv
// with these weights, channel layouts and strides.
void check_conv2d_args(const Conv2dShape& shape, const ConvWeights& weights, const Conv2dGeometry& g, bool winograd) {
  if (winograd && (shape.kernel != 3 || shape.stride != 1))
    throw Error(ErrorCode::InvalidArgument, "conv2d: Winograd weights need a 3x3 stride-1 conv");
  if (weights.weights.count !=
      packed_weights_count(shape.in_channels, shape.out_channels, shape.kernel * shape.kernel, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "conv2d: the packed weights do not match the shape and layout");
  if ((g.packed_in && shape.in_channels % 4 != 0) || (g.packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed channel layout needs a multiple of 4 channels");
  if (g.packed_in && (g.in_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed input needs a batch stride of whole texels");
  if (g.packed_out && (g.out_stride % 4 != 0 || g.res_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed output needs batch strides of whole texels");
}

// Batch items per dispatch: halved until no binding exceeds its limit, then at most the
// test hook's max_batch_per_dispatch.
int conv2d_items_per_dispatch(const vk::Device& device, const Conv2dShape& shape, const Conv2dArgs& args,
                              const Conv2dGeometry& g) {
  const ConvBindingLimits limits = conv_binding_limits(device);
  const int fitting = halve_until_fits(args.batch, [&](int n) {
    return items_span(n, g.in_stride, g.in_item) <= limits.input(g.packed_in) &&
           items_span(n, g.out_stride, g.out_item) <= limits.storage &&
           (!shape.residual || items_span(n, g.res_stride, g.out_item) <= limits.texel);
  });
  return args.max_batch_per_dispatch > 0 ? std::min(fitting, args.max_batch_per_dispatch) : fitting;
}

// How the direct or pixel-lane Winograd kernel covers the output, and its bound weights.
struct Conv2dLaunch {
  const vk::ComputePipeline* pipeline = nullptr;
  int oc_groups = 0;  // dispatch z per batch item
  int strips_x = 0;   // Winograd only
  size_t invocations_x = 0;
  // conv2d.comp stores a packed output, and reads its residual, a texel at a time.
  bool texel_epilogue = false;
  BoundSpan weights, epilogue;
};

// Winograd: one invocation per strip of `tiles` 2x2 tiles of a tile row, in a d-strided pattern
// (see conv2d_winograd.comp); direct: one per 16-pixel run of a row.
Conv2dLaunch conv2d_launch(OpContext& ctx, const Conv2dShape& shape, const ConvWeights& weights,
                           const Conv2dGeometry& g, bool winograd) {
  const ConvTiling tiling = conv_tiling(shape.out_channels);
  const int d = shape.dilation;
  const int tiles = winograd ? winograd_strip_tiles(g.out_w, d) : 0;
  const int tile_rows = winograd ? d * static_cast<int>(div_up(div_up(g.out_h, d), 2)) : 0;
  const int oc_blocks = (shape.out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int blocks_per_invocation = winograd_blocks_per_invocation(shape.in_channels, oc_blocks);
  Conv2dLaunch launch;
  launch.strips_x = winograd ? d * static_cast<int>(div_up(div_up(g.out_w, d), 2 * tiles)) : 0;
  launch.oc_groups = winograd ? oc_blocks / blocks_per_invocation : tiling.oc_blocks;
  launch.pipeline =
      winograd ? &ctx.pipelines.get<shaders::conv2d_winograd>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                               .HAS_RESIDUAL = g.residual_mode,
                                                               .DILATION = d,
                                                               .TILES = tiles,
                                                               .PACKED_IN = g.packed_in ? 1 : 0,
                                                               .PACKED_OUT = g.packed_out ? 1 : 0,
                                                               .OC_BLOCKS = blocks_per_invocation})
               : &ctx.pipelines.get<shaders::conv2d>({.KERNEL = shape.kernel,
                                                      .ACTIVATION = static_cast<int32_t>(shape.activation),
                                                      .HAS_RESIDUAL = g.residual_mode,
                                                      .STRIDE = shape.stride,
                                                      .DILATION = shape.dilation,
                                                      .OC_VECS = tiling.oc_vecs,
                                                      .PACKED_IN = g.packed_in ? 1 : 0,
                                                      .PACKED_OUT = g.packed_out ? 1 : 0});
  launch.weights = bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT);
  launch.epilogue = bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT);
  launch.texel_epilogue = g.packed_out && !winograd;
  launch.invocations_x = winograd ? static_cast<size_t>(launch.strips_x) * tile_rows
                                  : static_cast<size_t>(div_up(g.out_w, shaders::conv2d::Constants{}.PX)) * g.out_h;
  return launch;
}

// One dispatch over the batch items [first, first + count).
void record_conv2d_items(OpContext& ctx, const Conv2dShape& shape, const Conv2dArgs& args, const Conv2dGeometry& g,
                         const Conv2dLaunch& launch, int first, int count) {
  BoundSpan in = bind_texels(ctx.device, args.input.sub(first * g.in_stride, items_span(count, g.in_stride, g.in_item)),
                             g.packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
  BoundSpan out =
      bind_output(ctx.device, args.output.sub(first * g.out_stride, items_span(count, g.out_stride, g.out_item)),
                  launch.texel_epilogue, "conv2d");
  BoundSpan res =
      shape.residual ? bind_texels(ctx.device,
                                   args.residual.sub(first * g.res_stride, items_span(count, g.res_stride, g.out_item)),
                                   launch.texel_epilogue ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT)
                     : unused_texels(ctx.device, args.input, VK_FORMAT_R32_SFLOAT);
  const shaders::conv2d::Params pc{
      .in_base = push_int(in.base),
      .out_base = push_int(out.base),
      .res_base = push_int(res.base),
      .w_base = push_int(launch.weights.base),
      .e_base = push_int(launch.epilogue.base),
      .in_c = shape.in_channels,
      .in_h = args.in_h,
      .in_w = args.in_w,
      .out_c = shape.out_channels,
      .out_h = g.out_h,
      .out_w = g.out_w,
      .pad = shape.padding,
      .in_batch_stride = push_int(g.packed_in ? g.in_stride / 4 : g.in_stride),
      .out_batch_stride = push_int(g.out_stride),
      .res_batch_stride = push_int(launch.texel_epilogue ? g.res_stride / 4 : g.res_stride),
      .oc_groups = launch.oc_groups,
      .strips_x = launch.strips_x};
  const vk::BufferBinding bindings[] = {in.binding, launch.weights.binding, launch.epilogue.binding, out.binding,
                                        res.binding};
  ctx.recorder.dispatch(*launch.pipeline, bindings, pc, launch.invocations_x, 1,
                        static_cast<size_t>(count) * launch.oc_groups);
}

}  // namespace

void record_conv2d(OpContext& ctx, const Conv2dShape& shape, const ConvWeights& weights, const Conv2dArgs& args) {
  const Conv2dGeometry g = conv2d_geometry(shape, args);
  count_conv_work(ctx, static_cast<double>(args.batch) * g.out_item * shape.in_channels * shape.kernel * shape.kernel,
                  weights.kernel.layout);
  if (is_oc_lanes_layout(weights.kernel.layout)) {
    record_conv2d_oc_lanes(ctx, shape, weights, args, g);
    return;
  }
  const bool winograd = weights.kernel.layout == ConvLayout::Winograd2x2;
  check_conv2d_args(shape, weights, g, winograd);
  const int per_dispatch = conv2d_items_per_dispatch(ctx.device, shape, args, g);
  const Conv2dLaunch launch = conv2d_launch(ctx, shape, weights, g, winograd);
  for (int first = 0; first < args.batch; first += per_dispatch)
    record_conv2d_items(ctx, shape, args, g, launch, first, std::min(per_dispatch, args.batch - first));
}

}  // namespace vkdps::ops
