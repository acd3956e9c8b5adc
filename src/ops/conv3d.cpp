#include "ops/conv3d.hpp"

#include <algorithm>
#include <string>

#include "shaders/conv3d.spv.h"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {

const vk::ShaderCode kShader{"conv3d", conv3d_spv, sizeof(conv3d_spv), 5};

struct PushConstants {
  uint32_t in_base, out_base, res_base;
  uint32_t w_base, e_base;
  int32_t in_c, out_c, depth, h, w;
  int32_t first_label, in_label_first, out_label_first;
  int32_t oc_blocks;
};
static_assert(sizeof(PushConstants) <= 128);

constexpr int kPixelsPerInvocation = 4;
constexpr int kGroupX = 8, kGroupY = 8;

}  // namespace

void record_conv3d(OpContext& ctx, const Conv3dShape& shape, const ConvWeights& weights,
                   const Conv3dArgs& args) {
  if (shape.activation == Activation::LeakyReLU)
    throw Error(ErrorCode::InvalidArgument, "conv3d supports no LeakyReLU");
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const size_t in_label = shape.in_channels * plane, out_label = shape.out_channels * plane;
  const size_t limit = max_binding_elements(ctx.device);
  // A chunk of n output labels reads n + 2 input labels (one halo label each side).
  const size_t by_input = limit / in_label, by_output = limit / out_label;
  if (by_input < 3 || by_output < 1)
    throw Error(ErrorCode::LimitExceeded,
                "conv3d: one label of " + std::to_string(shape.in_channels) + "x" +
                    std::to_string(args.h) + "x" + std::to_string(args.w) +
                    " floats does not fit the device's storage-buffer binding limit");
  int chunk = static_cast<int>(std::min<size_t>({by_input - 2, by_output, static_cast<size_t>(args.depth)}));
  if (args.max_labels_per_dispatch > 0) chunk = std::min(chunk, args.max_labels_per_dispatch);
  const int oc_blocks = (shape.out_channels + kOutChannelBlock - 1) / kOutChannelBlock;

  const auto& pipeline = ctx.pipelines.get(
      kShader, {static_cast<uint32_t>(shape.activation), shape.residual ? 1u : 0u});
  BoundSpan w = bind_span(ctx.device, weights.weights, false);
  BoundSpan e = bind_span(ctx.device, weights.epilogue, false);
  for (int d0 = 0; d0 < args.depth; d0 += chunk) {
    const int d1 = std::min(args.depth, d0 + chunk);
    const int in_first = std::max(0, d0 - 1), in_last = std::min(args.depth, d1 + 1);
    BoundSpan in = bind_span(ctx.device, args.input.sub(in_first * in_label, (in_last - in_first) * in_label), false);
    BoundSpan out = bind_span(ctx.device, args.output.sub(d0 * out_label, (d1 - d0) * out_label), true);
    BoundSpan res = shape.residual
                        ? bind_span(ctx.device, args.residual.sub(d0 * out_label, (d1 - d0) * out_label), false)
                        : e;  // unused by the shader
    PushConstants pc{in.base, out.base, res.base, w.base / 4, e.base / 4,
                     shape.in_channels, shape.out_channels, args.depth, args.h, args.w,
                     d0, in_first, d0, oc_blocks};
    const vk::BufferBinding bindings[] = {in.binding, w.binding, e.binding, out.binding, res.binding};
    ctx.recorder.dispatch(pipeline, bindings, &pc, sizeof(pc),
                          div_up(div_up(args.w, kPixelsPerInvocation), kGroupX), div_up(args.h, kGroupY),
                          static_cast<uint32_t>((d1 - d0) * oc_blocks));
  }
}

}  // namespace vkdps::ops
