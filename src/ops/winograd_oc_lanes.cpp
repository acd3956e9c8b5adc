#include "ops/winograd_oc_lanes.hpp"

#include <algorithm>
#include <string>

#include "ops/conv_kernels.hpp"
#include "shaders/winograd_oc_lanes.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {

int winograd_oc_lanes_padded_channels(int out_channels) { return (out_channels + 31) / 32 * 32; }

bool winograd_oc_lanes_supported(const vk::Device& device) {
  return device.subgroup_shuffle() && (device.subgroup_size() == 8 || device.subgroup_size() == 16);
}

void record_winograd_oc_lanes(OpContext& ctx, const WinogradOcLanesShape& shape, const ConvWeights& weights,
                              const WinogradOcLanesArgs& args) {
  if (!winograd_oc_lanes_supported(ctx.device))
    throw Error(ErrorCode::InvalidArgument,
                "Winograd convs with lanes over output channels need subgroups of 8 or 16 lanes with shuffles");
  if (shape.depth_taps != 1 && shape.depth_taps != 3)
    throw Error(ErrorCode::InvalidArgument, "Winograd convs have 1 or 3 depth taps");
  const bool label_maps = shape.residual_mode == 3;
  if (label_maps && shape.depth_taps != 3)
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: label maps are for 3x3x3 convs");
  const int d = shape.dilation;
  const int out_h = conv_output_size(args.in_h, 3, 1, d, shape.padding);
  const int out_w = conv_output_size(args.in_w, 3, 1, d, shape.padding);
  if (out_h <= 0 || out_w <= 0)
    throw Error(ErrorCode::InvalidArgument,
                "Winograd conv input " + std::to_string(args.in_h) + "x" + std::to_string(args.in_w) + " is too small");
  if (!is_oc_lanes_layout(weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: the weights are not in an oc-lanes layout");
  const int tile = winograd_tile(weights.kernel.layout);
  if (weights.weights.count !=
      packed_weights_count(shape.in_channels, shape.out_channels, 9 * shape.depth_taps, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: the packed weights do not match the shape and layout");
  if ((args.packed_in && shape.in_channels % 4 != 0) || (args.packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed channel layout needs a multiple of 4 channels");
  if (args.packed_in && args.in_item_stride % 4 != 0)
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed input needs an item stride of whole texels");
  if (args.packed_out && (args.out_item_stride % 4 != 0 || args.res_item_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed output needs item strides of whole texels");

  // Tiles in the d-strided pattern of the shader: a residue class of n outputs along x (or
  // y) takes ceil(n / tile) tiles.
  const int tiles_x = d * static_cast<int>(div_up(div_up(out_w, d), tile));
  const int tiles = tiles_x * d * static_cast<int>(div_up(div_up(out_h, d), tile));
  const uint32_t subgroup = ctx.device.subgroup_size();
  const int oc_pad = winograd_oc_lanes_padded_channels(shape.out_channels);
  const int oc_blocks = oc_lanes_blocks_per_lane(oc_pad, subgroup);
  const auto& pipeline =
      ctx.pipelines.get<shaders::winograd_oc_lanes>({.SUBGROUP = static_cast<int32_t>(subgroup),
                                                     .PACKED_IN = args.packed_in ? 1 : 0,
                                                     .OC_BLOCKS = oc_blocks,
                                                     .TILE = tile,
                                                     .PACKED_OUT = args.packed_out ? 1 : 0,
                                                     .WEIGHTS_FIRST = weights.kernel.weights_first ? 1 : 0});

  // Items per dispatch: as many as every binding holds (a 3x3x3 conv's input also holds
  // the neighbouring item on each side).
  const size_t in_item = static_cast<size_t>(shape.in_channels) * args.in_h * args.in_w;
  const size_t out_item = static_cast<size_t>(shape.out_channels) * out_h * out_w;
  const size_t in_stride = args.in_item_stride, out_stride = args.out_item_stride, res_stride = args.res_item_stride;
  const int halo = shape.depth_taps / 2;
  auto span_of = [](size_t items, size_t stride, size_t item) { return (items - 1) * stride + item; };
  const size_t storage_limit = max_binding_elements(ctx.device);
  const size_t texel_limit = max_texel_binding_elements(ctx.device);
  auto fits = [&](int n) {
    const int reach = std::min(args.items, n + 2 * halo);
    return span_of(reach, in_stride, in_item) <= (args.packed_in ? 4 * texel_limit : texel_limit) &&
           span_of(n, out_stride, out_item) <= storage_limit &&
           (shape.residual_mode == 0 || span_of(label_maps ? 3 : n, res_stride, out_item) <= texel_limit);
  };
  int per_dispatch = args.max_items_per_dispatch > 0 ? std::min(args.max_items_per_dispatch, args.items) : args.items;
  while (per_dispatch > 1 && !fits(per_dispatch)) per_dispatch = (per_dispatch + 1) / 2;
  if (!fits(per_dispatch))
    throw Error(ErrorCode::LimitExceeded, "Winograd conv: one item of " + std::to_string(shape.in_channels) + "x" +
                                              std::to_string(args.in_h) + "x" + std::to_string(args.in_w) +
                                              " floats does not fit the device's binding limits");

  BoundSpan u = bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT);
  BoundSpan e = bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT);
  auto i32 = [](size_t v) { return static_cast<int32_t>(v); };
  for (int o0 = 0; o0 < args.items; o0 += per_dispatch) {
    const int o1 = std::min(args.items, o0 + per_dispatch);
    const int i0 = std::max(0, o0 - halo), i1 = std::min(args.items, o1 + halo);
    BoundSpan in = bind_texels(ctx.device, args.input.sub(i0 * in_stride, span_of(i1 - i0, in_stride, in_item)),
                               args.packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
    BoundSpan out = bind_output(ctx.device, args.output.sub(o0 * out_stride, span_of(o1 - o0, out_stride, out_item)),
                                args.packed_out, "Winograd conv");
    const VkFormat res_format = args.packed_out ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT;
    // Label maps: all three, whichever labels this dispatch has.
    BoundSpan res =
        label_maps ? bind_texels(ctx.device, args.residual.sub(0, span_of(3, res_stride, out_item)), res_format)
        : shape.residual_mode != 0
            ? bind_texels(ctx.device, args.residual.sub(o0 * res_stride, span_of(o1 - o0, res_stride, out_item)),
                          res_format)
            : unused_texels(ctx.device, weights.weights, res_format);  // the weights: whole texels
    const shaders::winograd_oc_lanes::Params params{.in_base = i32(in.base),
                                                    .out_base = i32(out.base),
                                                    .res_base = i32(res.base),
                                                    .u_base = i32(u.base),
                                                    .e_base = i32(e.base),
                                                    .in_c = shape.in_channels,
                                                    .in_h = args.in_h,
                                                    .in_w = args.in_w,
                                                    .out_c = shape.out_channels,
                                                    .out_h = out_h,
                                                    .out_w = out_w,
                                                    .pad = shape.padding,
                                                    .in_item_stride = i32(args.packed_in ? in_stride / 4 : in_stride),
                                                    .out_item_stride = i32(out_stride),
                                                    .res_item_stride = i32(res_stride),
                                                    .tiles_x = tiles_x,
                                                    .tiles = tiles,
                                                    .oc_pad = oc_pad,
                                                    .depth_taps = shape.depth_taps,
                                                    .in_item_shift = o0 - i0,
                                                    .in_items = i1 - i0,
                                                    .first_item = o0,
                                                    .items = args.items,
                                                    .activation = static_cast<int32_t>(shape.activation),
                                                    .has_residual = shape.residual_mode,
                                                    .dilation = d};
    const vk::BufferBinding bindings[] = {in.binding, u.binding, e.binding, out.binding, res.binding};
    // Workgroups of 16 invocations: x over blocks of subgroup x oc_blocks output channels,
    // y over groups of 16 tiles, z over items.
    ctx.recorder.dispatch(pipeline, bindings, params, static_cast<size_t>(oc_pad / (subgroup * oc_blocks)) * 16,
                          div_up(tiles, 16), o1 - o0);
  }
}

}  // namespace vkdps::ops
