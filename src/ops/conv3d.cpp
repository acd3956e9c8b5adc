#include "ops/conv3d.hpp"

#include <algorithm>
#include <string>

#include "ops/conv_kernels.hpp"
#include "ops/winograd_oc_lanes.hpp"
#include "shaders/conv3d.hpp"
#include "shaders/conv3d_winograd.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {

// Both shaders include conv3d_params.glsl: one Params fills either.
static_assert(shaders::conv3d::params_layout == shaders::conv3d_winograd::params_layout);

namespace {

// One label of the input and of the output, in floats, and their channel layouts.
struct Conv3dGeometry {
  size_t in_label = 0, out_label = 0;
  bool packed_in = false, packed_out = false;
};

// Weights in an oc-lanes layout: the conv runs in winograd_oc_lanes.comp, labels as its items.
void record_conv3d_oc_lanes(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights,
                            const Conv3dArgs& args, const Conv3dGeometry& g) {
  if (shape.residual_before_activation && !shape.residual)
    throw Error(ErrorCode::InvalidArgument, "conv3d: label maps before the activation need a residual");
  record_winograd_oc_lanes(ctx,
                           {shape.in_channels, shape.out_channels, 1, 1, 3, shape.activation,
                            !shape.residual                    ? 0
                            : shape.residual_before_activation ? 3
                                                               : 1},
                           weights,
                           {.input = args.input,
                            .output = args.output,
                            .residual = args.residual,
                            .items = args.depth,
                            .in_h = args.h,
                            .in_w = args.w,
                            .in_item_stride = g.in_label,
                            .out_item_stride = g.out_label,
                            .res_item_stride = g.out_label,
                            .packed_in = g.packed_in,
                            .packed_out = g.packed_out,
                            .max_items_per_dispatch = args.max_labels_per_dispatch});
}

// Output labels per dispatch: as many as every binding holds, at most the test hook's
// max_labels_per_dispatch; throws LimitExceeded when not even one label fits.
int conv3d_labels_per_dispatch(const vk::Device& device, const Conv3dShape& shape, const Conv3dArgs& args,
                               const Conv3dGeometry& g) {
  const ConvBindingLimits limits = conv_binding_limits(device);
  // A chunk of n output labels reads n + 2 input labels (one halo label each side).
  const size_t by_input = limits.input(g.packed_in) / g.in_label;
  const size_t by_output = std::min(limits.storage, limits.texel) / g.out_label;
  if (by_input < 3 || by_output < 1)
    throw Error(ErrorCode::LimitExceeded, "conv3d: one label of " + std::to_string(shape.in_channels) + "x" +
                                              std::to_string(args.h) + "x" + std::to_string(args.w) +
                                              " floats does not fit the device's binding limits");
  const int chunk = static_cast<int>(std::min<size_t>({by_input - 2, by_output, static_cast<size_t>(args.depth)}));
  return args.max_labels_per_dispatch > 0 ? std::min(chunk, args.max_labels_per_dispatch) : chunk;
}

// Throws InvalidArgument where the direct or pixel-lane Winograd kernel cannot run the conv
// with these weights and channel layouts; returns the shader's HAS_RESIDUAL.
int32_t check_conv3d_args(const Conv3dShape& shape, const ConvWeights& weights, const Conv3dGeometry& g,
                          bool winograd) {
  if (shape.residual_before_activation && (!shape.residual || !winograd))
    throw Error(ErrorCode::InvalidArgument,
                "conv3d: a residual before the activation needs a residual and Winograd weights");
  const int32_t residual_mode = !shape.residual ? 0 : shape.residual_before_activation ? 2 : 1;
  if (g.packed_out && !winograd)
    throw Error(ErrorCode::InvalidArgument, "conv3d: a packed output needs Winograd weights");
  if ((g.packed_in && shape.in_channels % 4 != 0) || (g.packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv3d: a packed channel layout needs a multiple of 4 channels");
  if (weights.weights.count != packed_weights_count(shape.in_channels, shape.out_channels, 27, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "conv3d: the packed weights do not match the shape and layout");
  return residual_mode;
}

// How the direct or pixel-lane Winograd kernel covers the output, and its bound weights.
struct Conv3dLaunch {
  const vk::ComputePipeline* pipeline = nullptr;
  int oc_groups = 0;  // dispatch z per label
  int strips_x = 0;
  size_t invocations_x = 0;
  BoundSpan weights, epilogue;
};

// One invocation per strip of a tile row (Winograd) or per run of a row (direct).
Conv3dLaunch conv3d_launch(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights, const Conv3dArgs& args,
                           const Conv3dGeometry& g, bool winograd, int32_t residual_mode) {
  const ConvTiling tiling = conv_tiling(shape.out_channels);
  const int oc_blocks = (shape.out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int blocks_per_invocation = winograd_blocks_per_invocation(shape.in_channels, oc_blocks);
  const int tiles = winograd_strip_tiles(args.w, 1);
  Conv3dLaunch launch;
  launch.oc_groups = winograd ? oc_blocks / blocks_per_invocation : tiling.oc_blocks;
  launch.strips_x = static_cast<int>(div_up(args.w, 2 * tiles));
  launch.pipeline =
      winograd ? &ctx.pipelines.get<shaders::conv3d_winograd>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                               .HAS_RESIDUAL = residual_mode,
                                                               .TILES = tiles,
                                                               .PACKED_IN = g.packed_in ? 1 : 0,
                                                               .PACKED_OUT = g.packed_out ? 1 : 0,
                                                               .OC_BLOCKS = blocks_per_invocation})
               : &ctx.pipelines.get<shaders::conv3d>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                      .HAS_RESIDUAL = shape.residual ? 1 : 0,
                                                      .OC_VECS = tiling.oc_vecs,
                                                      .PACKED_IN = g.packed_in ? 1 : 0});
  launch.weights = bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT);
  launch.epilogue = bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT);
  launch.invocations_x = winograd ? static_cast<size_t>(launch.strips_x) * div_up(args.h, 2)
                                  : static_cast<size_t>(div_up(args.w, shaders::conv3d::Constants{}.PX)) * args.h;
  return launch;
}

// One dispatch over the output labels [first, end).
void record_conv3d_labels(OpContext& ctx, const Conv3dShape& shape, const Conv3dArgs& args, const Conv3dGeometry& g,
                          const Conv3dLaunch& launch, int first, int end) {
  const size_t in_label = g.in_label, out_label = g.out_label;
  const int in_first = std::max(0, first - 1), in_end = std::min(args.depth, end + 1);
  BoundSpan in = bind_texels(ctx.device, args.input.sub(in_first * in_label, (in_end - in_first) * in_label),
                             g.packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
  BoundSpan out = bind_span(ctx.device, args.output.sub(first * out_label, (end - first) * out_label), true);
  BoundSpan res = shape.residual_before_activation
                      ? bind_texels(ctx.device, args.residual.sub(0, 3 * out_label), VK_FORMAT_R32_SFLOAT)
                  : shape.residual
                      ? bind_texels(ctx.device, args.residual.sub(first * out_label, (end - first) * out_label),
                                    VK_FORMAT_R32_SFLOAT)
                      : unused_texels(ctx.device, args.input, VK_FORMAT_R32_SFLOAT);
  const shaders::conv3d::Params pc{.in_base = push_int(in.base),
                                   .out_base = push_int(out.base),
                                   .res_base = push_int(res.base),
                                   .w_base = push_int(launch.weights.base),
                                   .e_base = push_int(launch.epilogue.base),
                                   .in_c = shape.in_channels,
                                   .out_c = shape.out_channels,
                                   .depth = args.depth,
                                   .h = args.h,
                                   .w = args.w,
                                   .first_label = first,
                                   .in_label_first = in_first,
                                   .out_label_first = first,
                                   .oc_groups = launch.oc_groups,
                                   .strips_x = launch.strips_x};
  const vk::BufferBinding bindings[] = {in.binding, launch.weights.binding, launch.epilogue.binding, out.binding,
                                        res.binding};
  ctx.recorder.dispatch(*launch.pipeline, bindings, pc, launch.invocations_x, 1,
                        static_cast<size_t>(end - first) * launch.oc_groups);
}

}  // namespace

void record_conv3d(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights, const Conv3dArgs& args) {
  if (shape.activation == Activation::LeakyReLU)
    throw Error(ErrorCode::InvalidArgument, "conv3d supports no LeakyReLU");
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const Conv3dGeometry g{shape.in_channels * plane, shape.out_channels * plane,
                         args.input_layout == ChannelLayout::Packed4, args.output_layout == ChannelLayout::Packed4};
  count_conv_work(ctx, static_cast<double>(args.depth) * g.out_label * shape.in_channels * 27, weights.kernel.layout);
  if (is_oc_lanes_layout(weights.kernel.layout)) {
    record_conv3d_oc_lanes(ctx, shape, weights, args, g);
    return;
  }
  const int chunk = conv3d_labels_per_dispatch(ctx.device, shape, args, g);
  const bool winograd = weights.kernel.layout == ConvLayout::Winograd2x2;
  const int32_t residual_mode = check_conv3d_args(shape, weights, g, winograd);
  const Conv3dLaunch launch = conv3d_launch(ctx, shape, weights, args, g, winograd, residual_mode);
  for (int first = 0; first < args.depth; first += chunk)
    record_conv3d_labels(ctx, shape, args, g, launch, first, std::min(args.depth, first + chunk));
}

}  // namespace vkdps::ops
