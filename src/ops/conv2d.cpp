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

void record_conv2d(OpContext& ctx, const Conv2dShape& shape, const ConvWeights& weights, const Conv2dArgs& args) {
  if (shape.kernel != 1 && shape.kernel != 3)
    throw Error(ErrorCode::InvalidArgument, "conv2d supports kernel 1 or 3, got " + std::to_string(shape.kernel));
  const int out_h = conv_output_size(args.in_h, shape.kernel, shape.stride, shape.dilation, shape.padding);
  const int out_w = conv_output_size(args.in_w, shape.kernel, shape.stride, shape.dilation, shape.padding);
  if (out_h <= 0 || out_w <= 0)
    throw Error(ErrorCode::InvalidArgument,
                "conv2d input " + std::to_string(args.in_h) + "x" + std::to_string(args.in_w) + " is too small");
  const size_t in_item = static_cast<size_t>(shape.in_channels) * args.in_h * args.in_w;
  const size_t out_item = static_cast<size_t>(shape.out_channels) * out_h * out_w;
  const size_t in_stride = args.in_batch_stride ? args.in_batch_stride : in_item;
  const size_t out_stride = args.out_batch_stride ? args.out_batch_stride : out_item;
  const size_t res_stride = args.residual_shared ? 0 : args.res_batch_stride ? args.res_batch_stride : out_item;
  const bool packed_in = args.input_layout == ChannelLayout::Packed4;
  const bool packed_out = args.output_layout == ChannelLayout::Packed4;
  if (shape.residual_before_activation && !shape.residual)
    throw Error(ErrorCode::InvalidArgument, "conv2d: a residual before the activation needs a residual");
  const int32_t residual_mode = !shape.residual ? 0 : shape.residual_before_activation ? 2 : 1;
  count_conv_work(ctx, static_cast<double>(args.batch) * out_item * shape.in_channels * shape.kernel * shape.kernel,
                  weights.kernel.layout);
  if (is_oc_lanes_layout(weights.kernel.layout)) {
    if (shape.kernel != 3 || shape.stride != 1)
      throw Error(ErrorCode::InvalidArgument, "conv2d: Winograd weights need a 3x3 stride-1 conv");
    record_winograd_oc_lanes(
        ctx, {shape.in_channels, shape.out_channels, shape.dilation, shape.padding, 1, shape.activation, residual_mode},
        weights,
        {.input = args.input,
         .output = args.output,
         .residual = args.residual,
         .items = args.batch,
         .in_h = args.in_h,
         .in_w = args.in_w,
         .in_item_stride = in_stride,
         .out_item_stride = out_stride,
         .res_item_stride = res_stride,
         .packed_in = packed_in,
         .packed_out = packed_out,
         .max_items_per_dispatch = args.max_batch_per_dispatch});
    return;
  }
  const bool winograd = weights.kernel.layout == ConvLayout::Winograd2x2;
  if (winograd && (shape.kernel != 3 || shape.stride != 1))
    throw Error(ErrorCode::InvalidArgument, "conv2d: Winograd weights need a 3x3 stride-1 conv");
  if (weights.weights.count !=
      packed_weights_count(shape.in_channels, shape.out_channels, shape.kernel * shape.kernel, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "conv2d: the packed weights do not match the shape and layout");
  if ((packed_in && shape.in_channels % 4 != 0) || (packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed channel layout needs a multiple of 4 channels");
  if (packed_in && (in_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed input needs a batch stride of whole texels");
  if (packed_out && (out_stride % 4 != 0 || res_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "conv2d: a packed output needs batch strides of whole texels");
  const ConvTiling tiling = conv_tiling(shape.out_channels);

  // Split the batch so that no binding exceeds its limit: the output is a storage buffer,
  // the input and residual are texel buffers.
  const size_t storage_limit = max_binding_elements(ctx.device);
  const size_t texel_limit = max_texel_binding_elements(ctx.device);
  const size_t in_limit = packed_in ? 4 * texel_limit : texel_limit;  // in floats
  auto span_of = [](size_t items, size_t stride, size_t item) { return (items - 1) * stride + item; };
  int per_dispatch = args.batch;
  while (per_dispatch > 1 && (span_of(per_dispatch, in_stride, in_item) > in_limit ||
                              span_of(per_dispatch, out_stride, out_item) > storage_limit ||
                              (shape.residual && span_of(per_dispatch, res_stride, out_item) > texel_limit)))
    per_dispatch = (per_dispatch + 1) / 2;
  if (args.max_batch_per_dispatch > 0) per_dispatch = std::min(per_dispatch, args.max_batch_per_dispatch);

  // Winograd: strips of `tiles` 2x2 tiles, in a d-strided pattern (see conv2d_winograd.comp);
  // direct: 16-pixel runs of a row.
  const int d = shape.dilation;
  const int tiles = winograd ? winograd_strip_tiles(out_w, d) : 0;
  const int strips_x = winograd ? d * static_cast<int>(div_up(div_up(out_w, d), 2 * tiles)) : 0;
  const int tile_rows = winograd ? d * static_cast<int>(div_up(div_up(out_h, d), 2)) : 0;
  const int oc_blocks = (shape.out_channels + kOutChannelBlock - 1) / kOutChannelBlock;
  const int blocks_per_invocation = winograd_blocks_per_invocation(shape.in_channels, oc_blocks);
  const int oc_groups = winograd ? oc_blocks / blocks_per_invocation : tiling.oc_blocks;
  const auto& pipeline =
      winograd ? ctx.pipelines.get<shaders::conv2d_winograd>({.ACTIVATION = static_cast<int32_t>(shape.activation),
                                                              .HAS_RESIDUAL = residual_mode,
                                                              .DILATION = d,
                                                              .TILES = tiles,
                                                              .PACKED_IN = packed_in ? 1 : 0,
                                                              .PACKED_OUT = packed_out ? 1 : 0,
                                                              .OC_BLOCKS = blocks_per_invocation})
               : ctx.pipelines.get<shaders::conv2d>({.KERNEL = shape.kernel,
                                                     .ACTIVATION = static_cast<int32_t>(shape.activation),
                                                     .HAS_RESIDUAL = residual_mode,
                                                     .STRIDE = shape.stride,
                                                     .DILATION = shape.dilation,
                                                     .OC_VECS = tiling.oc_vecs,
                                                     .PACKED_IN = packed_in ? 1 : 0,
                                                     .PACKED_OUT = packed_out ? 1 : 0});
  BoundSpan w = bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT);
  BoundSpan e = bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT);
  // conv2d.comp stores a packed output, and reads its residual, a texel at a time.
  const bool texel_epilogue = packed_out && !winograd;
  // One invocation per strip of a tile row (Winograd) or per run of a row (direct).
  const size_t invocations_x = winograd ? static_cast<size_t>(strips_x) * tile_rows
                                        : static_cast<size_t>(div_up(out_w, shaders::conv2d::Constants{}.PX)) * out_h;
  for (int n0 = 0; n0 < args.batch; n0 += per_dispatch) {
    const int count = std::min(per_dispatch, args.batch - n0);
    BoundSpan in = bind_texels(ctx.device, args.input.sub(n0 * in_stride, span_of(count, in_stride, in_item)),
                               packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
    BoundSpan out = bind_output(ctx.device, args.output.sub(n0 * out_stride, span_of(count, out_stride, out_item)),
                                texel_epilogue, "conv2d");
    BoundSpan res =
        shape.residual
            ? bind_texels(ctx.device, args.residual.sub(n0 * res_stride, span_of(count, res_stride, out_item)),
                          texel_epilogue ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT)
            : unused_texels(ctx.device, args.input, VK_FORMAT_R32_SFLOAT);
    auto i32 = [](size_t v) { return static_cast<int32_t>(v); };
    const shaders::conv2d::Params pc{.in_base = i32(in.base),
                                     .out_base = i32(out.base),
                                     .res_base = i32(res.base),
                                     .w_base = i32(w.base),
                                     .e_base = i32(e.base),
                                     .in_c = shape.in_channels,
                                     .in_h = args.in_h,
                                     .in_w = args.in_w,
                                     .out_c = shape.out_channels,
                                     .out_h = out_h,
                                     .out_w = out_w,
                                     .pad = shape.padding,
                                     .in_batch_stride = i32(packed_in ? in_stride / 4 : in_stride),
                                     .out_batch_stride = i32(out_stride),
                                     .res_batch_stride = i32(texel_epilogue ? res_stride / 4 : res_stride),
                                     .oc_groups = oc_groups,
                                     .strips_x = strips_x};
    const vk::BufferBinding bindings[] = {in.binding, w.binding, e.binding, out.binding, res.binding};
    ctx.recorder.dispatch(pipeline, bindings, pc, invocations_x, 1, static_cast<size_t>(count) * oc_groups);
  }
}

}  // namespace vkdps::ops
