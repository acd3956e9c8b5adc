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

void record_conv3d(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights, const Conv3dArgs& args) {
  if (shape.activation == Activation::LeakyReLU)
    throw Error(ErrorCode::InvalidArgument, "conv3d supports no LeakyReLU");
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const size_t in_label = shape.in_channels * plane, out_label = shape.out_channels * plane;
  const bool packed_in = args.input_layout == ChannelLayout::Packed4;
  const bool packed_out = args.output_layout == ChannelLayout::Packed4;
  count_conv_work(ctx, static_cast<double>(args.depth) * out_label * shape.in_channels * 27, weights.kernel.layout);
  if (is_oc_lanes_layout(weights.kernel.layout)) {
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
                              .in_item_stride = in_label,
                              .out_item_stride = out_label,
                              .res_item_stride = out_label,
                              .packed_in = packed_in,
                              .packed_out = packed_out,
                              .max_items_per_dispatch = args.max_labels_per_dispatch});
    return;
  }
  // The input and residual are texel buffers, the output a storage buffer: each has its own limit.
  const size_t texel_limit = max_texel_binding_elements(ctx.device);
  const size_t storage_limit = max_binding_elements(ctx.device);
  // A chunk of n output labels reads n + 2 input labels (one halo label each side).
  const size_t by_input = (packed_in ? 4 * texel_limit : texel_limit) / in_label;
  const size_t by_output = std::min(storage_limit, texel_limit) / out_label;
  if (by_input < 3 || by_output < 1)
    throw Error(ErrorCode::LimitExceeded, "conv3d: one label of " + std::to_string(shape.in_channels) + "x" +
                                              std::to_string(args.h) + "x" + std::to_string(args.w) +
                                              " floats does not fit the device's binding limits");
  int chunk = static_cast<int>(std::min<size_t>({by_input - 2, by_output, static_cast<size_t>(args.depth)}));
  if (args.max_labels_per_dispatch > 0) chunk = std::min(chunk, args.max_labels_per_dispatch);
  const bool winograd = weights.kernel.layout == ConvLayout::Winograd2x2;
  if (shape.residual_before_activation && (!shape.residual || !winograd))
    throw Error(ErrorCode::InvalidArgument,
                "conv3d: a residual before the activation needs a residual and Winograd weights");
  const int32_t residual_mode = !shape.residual ? 0 : shape.residual_before_activation ? 2 : 1;
  if (packed_out && !winograd)
    throw Error(ErrorCode::InvalidArgument, "conv3d: a packed output needs Winograd weights");
  if ((packed_in && shape.in_channels % 4 != 0) || (packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv3d: a packed channel layout needs a multiple of 4 channels");
  if (weights.weights.count != packed_weights_count(shape.in_channels, shape.out_channels, 27, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "conv3d: the packed weights do not match the shape and layout");
  const ConvTiling tiling = conv_tiling(shape.out_channels);
  const int oc_blocks = (shape.out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int blocks_per_invocation = winograd_blocks_per_invocation(shape.in_channels, oc_blocks);
  const int oc_groups = winograd ? oc_blocks / blocks_per_invocation : tiling.oc_blocks;
  const int tiles = winograd_strip_tiles(args.w, 1);
  const int strips_x = static_cast<int>(div_up(args.w, 2 * tiles));

  const auto& pipeline =
      winograd ? ctx.pipelines.get<shaders::conv3d_winograd>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                              .HAS_RESIDUAL = residual_mode,
                                                              .TILES = tiles,
                                                              .PACKED_IN = packed_in ? 1 : 0,
                                                              .PACKED_OUT = packed_out ? 1 : 0,
                                                              .OC_BLOCKS = blocks_per_invocation})
               : ctx.pipelines.get<shaders::conv3d>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                     .HAS_RESIDUAL = shape.residual ? 1 : 0,
                                                     .OC_VECS = tiling.oc_vecs,
                                                     .PACKED_IN = packed_in ? 1 : 0});
  BoundSpan w = bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT);
  BoundSpan e = bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT);
  // One invocation per strip of a tile row (Winograd) or per run of a row (direct).
  const size_t invocations_x = winograd ? static_cast<size_t>(strips_x) * div_up(args.h, 2)
                                        : static_cast<size_t>(div_up(args.w, shaders::conv3d::Constants{}.PX)) * args.h;
  for (int d0 = 0; d0 < args.depth; d0 += chunk) {
    const int d1 = std::min(args.depth, d0 + chunk);
    const int in_first = std::max(0, d0 - 1), in_last = std::min(args.depth, d1 + 1);
    BoundSpan in = bind_texels(ctx.device, args.input.sub(in_first * in_label, (in_last - in_first) * in_label),
                               packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
    BoundSpan out = bind_span(ctx.device, args.output.sub(d0 * out_label, (d1 - d0) * out_label), true);
    BoundSpan res = shape.residual_before_activation
                        ? bind_texels(ctx.device, args.residual.sub(0, 3 * out_label), VK_FORMAT_R32_SFLOAT)
                    : shape.residual ? bind_texels(ctx.device, args.residual.sub(d0 * out_label, (d1 - d0) * out_label),
                                                   VK_FORMAT_R32_SFLOAT)
                                     : unused_texels(ctx.device, args.input, VK_FORMAT_R32_SFLOAT);
    auto i32 = [](size_t v) { return static_cast<int32_t>(v); };
    const shaders::conv3d::Params pc{.in_base = i32(in.base),
                                     .out_base = i32(out.base),
                                     .res_base = i32(res.base),
                                     .w_base = i32(w.base),
                                     .e_base = i32(e.base),
                                     .in_c = shape.in_channels,
                                     .out_c = shape.out_channels,
                                     .depth = args.depth,
                                     .h = args.h,
                                     .w = args.w,
                                     .first_label = d0,
                                     .in_label_first = in_first,
                                     .out_label_first = d0,
                                     .oc_groups = oc_groups,
                                     .strips_x = strips_x};
    const vk::BufferBinding bindings[] = {in.binding, w.binding, e.binding, out.binding, res.binding};
    ctx.recorder.dispatch(pipeline, bindings, pc, invocations_x, 1, static_cast<size_t>(d1 - d0) * oc_groups);
  }
}

}  // namespace vkdps::ops
