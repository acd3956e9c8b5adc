#include "ops/winograd_oc_lanes.hpp"

#include <algorithm>
#include <string>

#include "ops/conv_kernels.hpp"
#include "shaders/winograd_oc_lanes.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

// Throws InvalidArgument where the device, the shape, the weights, the channel layouts or the
// item strides do not suit the kernel.
void check_oc_lanes_args(const vk::Device& device, const WinogradOcLanesShape& shape, const ConvWeights& weights,
                         const WinogradOcLanesArgs& args) {
  if (!winograd_oc_lanes_supported(device))
    throw Error(ErrorCode::InvalidArgument,
                "Winograd convs with lanes over output channels need subgroups of 8 or 16 lanes with shuffles");
  if (shape.depth_taps != 1 && shape.depth_taps != 3)
    throw Error(ErrorCode::InvalidArgument, "Winograd convs have 1 or 3 depth taps");
  if (shape.residual_mode == 3 && shape.depth_taps != 3)
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: label maps are for 3x3x3 convs");
  const int out_h = conv_output_size(args.in_h, 3, 1, shape.dilation, shape.padding);
  const int out_w = conv_output_size(args.in_w, 3, 1, shape.dilation, shape.padding);
  if (out_h <= 0 || out_w <= 0)
    throw Error(ErrorCode::InvalidArgument,
                "Winograd conv input " + std::to_string(args.in_h) + "x" + std::to_string(args.in_w) + " is too small");
  if (!is_oc_lanes_layout(weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: the weights are not in an oc-lanes layout");
  if (weights.weights.count !=
      packed_weights_count(shape.in_channels, shape.out_channels, 9 * shape.depth_taps, weights.kernel.layout))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: the packed weights do not match the shape and layout");
  if ((args.packed_in && shape.in_channels % 4 != 0) || (args.packed_out && shape.out_channels % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed channel layout needs a multiple of 4 channels");
  if (args.packed_in && args.in_item_stride % 4 != 0)
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed input needs an item stride of whole texels");
  if (args.packed_out && (args.out_item_stride % 4 != 0 || args.res_item_stride % 4 != 0))
    throw Error(ErrorCode::InvalidArgument, "Winograd conv: a packed output needs item strides of whole texels");
}

// The output and its tiles, the output channels as the lanes hold them, and one item of the
// input and output in floats.
struct OcLanesGeometry {
  int out_h = 0, out_w = 0;
  int tile = 0;                // outputs per tile side: 2 or 4
  int tiles_x = 0, tiles = 0;  // tiles of an item along x, and in all
  uint32_t subgroup = 0;
  int oc_pad = 0;     // output channels padded to 32
  int oc_blocks = 0;  // blocks of `subgroup` output channels per lane
  size_t in_item = 0, out_item = 0;
  int halo = 0;  // items a 3x3x3 conv's input holds on each side of its outputs'
  bool label_maps = false;
};

OcLanesGeometry oc_lanes_geometry(const vk::Device& device, const WinogradOcLanesShape& shape,
                                  const ConvWeights& weights, const WinogradOcLanesArgs& args) {
  const int d = shape.dilation;
  OcLanesGeometry g;
  g.out_h = conv_output_size(args.in_h, 3, 1, d, shape.padding);
  g.out_w = conv_output_size(args.in_w, 3, 1, d, shape.padding);
  g.tile = winograd_tile(weights.kernel.layout);
  // Tiles in the d-strided pattern of the shader: a residue class of n outputs along x (or
  // y) takes ceil(n / tile) tiles.
  g.tiles_x = d * static_cast<int>(div_up(div_up(g.out_w, d), g.tile));
  g.tiles = g.tiles_x * d * static_cast<int>(div_up(div_up(g.out_h, d), g.tile));
  g.subgroup = device.subgroup_size();
  g.oc_pad = winograd_oc_lanes_padded_channels(shape.out_channels);
  g.oc_blocks = oc_lanes_blocks_per_lane(g.oc_pad, g.subgroup);
  g.in_item = static_cast<size_t>(shape.in_channels) * args.in_h * args.in_w;
  g.out_item = static_cast<size_t>(shape.out_channels) * g.out_h * g.out_w;
  g.halo = shape.depth_taps / 2;
  g.label_maps = shape.residual_mode == 3;
  return g;
}

const vk::ComputePipeline& oc_lanes_pipeline(OpContext& ctx, const ConvWeights& weights,
                                             const WinogradOcLanesArgs& args, const OcLanesGeometry& g) {
  return ctx.pipelines.get<shaders::winograd_oc_lanes>({.SUBGROUP = static_cast<int32_t>(g.subgroup),
                                                        .PACKED_IN = args.packed_in ? 1 : 0,
                                                        .OC_BLOCKS = g.oc_blocks,
                                                        .TILE = g.tile,
                                                        .PACKED_OUT = args.packed_out ? 1 : 0,
                                                        .WEIGHTS_FIRST = weights.kernel.weights_first ? 1 : 0});
}

// Whether a dispatch of n output items fits every binding: its input also holds the halo
// items on each side, and label maps are all three maps whichever items it has.
bool oc_lanes_items_fit(const ConvBindingLimits& limits, const WinogradOcLanesShape& shape,
                        const WinogradOcLanesArgs& args, const OcLanesGeometry& g, int n) {
  const int reach = std::min(args.items, n + 2 * g.halo);
  return items_span(reach, args.in_item_stride, g.in_item) <= limits.input(args.packed_in) &&
         items_span(n, args.out_item_stride, g.out_item) <= limits.storage &&
         (shape.residual_mode == 0 ||
          items_span(g.label_maps ? 3 : n, args.res_item_stride, g.out_item) <= limits.texel);
}

// Items per dispatch: at most the test hook's max_items_per_dispatch, halved until they fit
// the bindings; throws LimitExceeded when one item does not.
int oc_lanes_items_per_dispatch(const vk::Device& device, const WinogradOcLanesShape& shape,
                                const WinogradOcLanesArgs& args, const OcLanesGeometry& g) {
  const ConvBindingLimits limits = conv_binding_limits(device);
  auto fits = [&](int n) { return oc_lanes_items_fit(limits, shape, args, g, n); };
  const int per_dispatch = halve_until_fits(
      args.max_items_per_dispatch > 0 ? std::min(args.max_items_per_dispatch, args.items) : args.items, fits);
  if (!fits(per_dispatch))
    throw Error(ErrorCode::LimitExceeded, "Winograd conv: one item of " + std::to_string(shape.in_channels) + "x" +
                                              std::to_string(args.in_h) + "x" + std::to_string(args.in_w) +
                                              " floats does not fit the device's binding limits");
  return per_dispatch;
}

// The pipeline and the bound weights every dispatch of a conv shares.
struct OcLanesKernel {
  const vk::ComputePipeline& pipeline;
  BoundSpan weights, epilogue;
};

// One dispatch over the output items [first, end).
void record_oc_lanes_items(OpContext& ctx, const OcLanesKernel& kernel, const WinogradOcLanesShape& shape,
                           const ConvWeights& weights, const WinogradOcLanesArgs& args, const OcLanesGeometry& g,
                           int first, int end) {
  const size_t in_stride = args.in_item_stride, out_stride = args.out_item_stride, res_stride = args.res_item_stride;
  const int in_first = std::max(0, first - g.halo), in_end = std::min(args.items, end + g.halo);
  BoundSpan in =
      bind_texels(ctx.device, args.input.sub(in_first * in_stride, items_span(in_end - in_first, in_stride, g.in_item)),
                  args.packed_in ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
  BoundSpan out =
      bind_output(ctx.device, args.output.sub(first * out_stride, items_span(end - first, out_stride, g.out_item)),
                  args.packed_out, "Winograd conv");
  const VkFormat res_format = args.packed_out ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT;
  // Label maps: all three, whichever labels this dispatch has.
  BoundSpan res =
      g.label_maps ? bind_texels(ctx.device, args.residual.sub(0, items_span(3, res_stride, g.out_item)), res_format)
      : shape.residual_mode != 0
          ? bind_texels(ctx.device,
                        args.residual.sub(first * res_stride, items_span(end - first, res_stride, g.out_item)),
                        res_format)
          : unused_texels(ctx.device, weights.weights, res_format);  // the weights: whole texels
  const shaders::winograd_oc_lanes::Params params{
      .in_base = push_int(in.base),
      .out_base = push_int(out.base),
      .res_base = push_int(res.base),
      .u_base = push_int(kernel.weights.base),
      .e_base = push_int(kernel.epilogue.base),
      .in_c = shape.in_channels,
      .in_h = args.in_h,
      .in_w = args.in_w,
      .out_c = shape.out_channels,
      .out_h = g.out_h,
      .out_w = g.out_w,
      .pad = shape.padding,
      .in_item_stride = push_int(args.packed_in ? in_stride / 4 : in_stride),
      .out_item_stride = push_int(out_stride),
      .res_item_stride = push_int(res_stride),
      .tiles_x = g.tiles_x,
      .tiles = g.tiles,
      .oc_pad = g.oc_pad,
      .depth_taps = shape.depth_taps,
      .in_item_shift = first - in_first,
      .in_items = in_end - in_first,
      .first_item = first,
      .items = args.items,
      .activation = static_cast<int32_t>(shape.activation),
      .has_residual = shape.residual_mode,
      .dilation = shape.dilation};
  const vk::BufferBinding bindings[] = {in.binding, kernel.weights.binding, kernel.epilogue.binding, out.binding,
                                        res.binding};
  // Workgroups of 16 invocations: x over blocks of subgroup x oc_blocks output channels,
  // y over groups of 16 tiles, z over items.
  ctx.recorder.dispatch(kernel.pipeline, bindings, params,
                        static_cast<size_t>(g.oc_pad / (g.subgroup * g.oc_blocks)) * 16, div_up(g.tiles, 16),
                        end - first);
}

}  // namespace

int winograd_oc_lanes_padded_channels(int out_channels) { return (out_channels + 31) / 32 * 32; }

bool winograd_oc_lanes_supported(const vk::Device& device) {
  return device.subgroup_shuffle() && (device.subgroup_size() == 8 || device.subgroup_size() == 16);
}

void record_winograd_oc_lanes(OpContext& ctx, const WinogradOcLanesShape& shape, const ConvWeights& weights,
                              const WinogradOcLanesArgs& args) {
  check_oc_lanes_args(ctx.device, shape, weights, args);
  const OcLanesGeometry g = oc_lanes_geometry(ctx.device, shape, weights, args);
  const vk::ComputePipeline& pipeline = oc_lanes_pipeline(ctx, weights, args, g);
  const int per_dispatch = oc_lanes_items_per_dispatch(ctx.device, shape, args, g);
  const OcLanesKernel kernel{pipeline, bind_texels(ctx.device, weights.weights, VK_FORMAT_R32G32B32A32_SFLOAT),
                             bind_texels(ctx.device, weights.epilogue, VK_FORMAT_R32G32B32A32_SFLOAT)};
  for (int first = 0; first < args.items; first += per_dispatch)
    record_oc_lanes_items(ctx, kernel, shape, weights, args, g, first, std::min(args.items, first + per_dispatch));
}

}  // namespace vkdps::ops
