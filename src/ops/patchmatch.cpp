#include "ops/patchmatch.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <string>

#include "shaders/patchmatch.hpp"
#include "vkdps/error.hpp"

namespace vkdps::ops {
namespace {
using RowMajor3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
}  // namespace

std::array<float, 24> patchmatch_source_geometry(const std::array<double, 9>& K_ref, const std::array<double, 9>& K_src,
                                                 const std::array<double, 9>& R, const std::array<double, 3>& t) {
  const Eigen::Matrix3d k_ref = Eigen::Map<const RowMajor3>(K_ref.data());
  const Eigen::Matrix3d k_src = Eigen::Map<const RowMajor3>(K_src.data());
  const Eigen::Matrix3d r = Eigen::Map<const RowMajor3>(R.data());
  const Eigen::Vector3d tv(t[0], t[1], t[2]);
  const Eigen::Matrix3d m = k_src * r * k_ref.inverse(), b = k_ref * r.transpose() * k_src.inverse();
  const Eigen::Vector3d k = k_src * tv, back = -(k_ref * r.transpose() * tv);
  std::array<float, 24> g{};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      g[4 * i + j] = static_cast<float>(m(i, j));
      g[12 + 4 * i + j] = static_cast<float>(b(i, j));
    }
    g[4 * i + 3] = static_cast<float>(k[i]);
    g[12 + 4 * i + 3] = static_cast<float>(back[i]);
  }
  return g;
}

std::array<float, 8> patchmatch_inverse_intrinsics(const std::array<double, 9>& K_ref) {
  const Eigen::Matrix3d inv = Eigen::Map<const RowMajor3>(K_ref.data()).inverse();
  return {static_cast<float>(inv(0, 0)), static_cast<float>(inv(0, 1)), static_cast<float>(inv(0, 2)), 0.0f,
          static_cast<float>(inv(1, 0)), static_cast<float>(inv(1, 1)), static_cast<float>(inv(1, 2)), 0.0f};
}

std::vector<float> patchmatch_quads(const float* grey, int h, int w) {
  std::vector<float> quads(static_cast<size_t>(h) * w * 4);
  for (int y = 0; y < h; ++y) {
    const int y1 = std::min(y + 1, h - 1);
    for (int x = 0; x < w; ++x) {
      const int x1 = std::min(x + 1, w - 1);
      float* q = &quads[(static_cast<size_t>(y) * w + x) * 4];
      const float i00 = grey[y * w + x], i10 = grey[y * w + x1], i01 = grey[y1 * w + x], i11 = grey[y1 * w + x1];
      q[0] = i00;
      q[1] = i10 - i00;
      q[2] = i01 - i00;
      q[3] = i11 - i10 - i01 + i00;
    }
  }
  return quads;
}

int patchmatch_max_sources() { return shaders::patchmatch::Constants{}.MAX_SOURCES; }

void record_patchmatch(OpContext& ctx, const PatchMatchArgs& args) {
  if (args.sources < 1 || args.sources > patchmatch_max_sources())
    throw Error(ErrorCode::InvalidArgument, "patchmatch: 1.." + std::to_string(patchmatch_max_sources()) +
                                                " source views, got " + std::to_string(args.sources));
  if (args.best < 1 || args.best > args.sources)
    throw Error(ErrorCode::InvalidArgument, "patchmatch: the best-view count must be 1.." +
                                                std::to_string(args.sources) + ", is " + std::to_string(args.best));
  const size_t plane = static_cast<size_t>(args.h) * args.w;
  const size_t src_plane = plane * args.sources;
  if (4 * src_plane > 4 * max_texel_binding_elements(ctx.device) || 4 * plane > max_binding_elements(ctx.device))
    throw Error(ErrorCode::LimitExceeded, "patchmatch: a " + std::to_string(args.w) + "x" + std::to_string(args.h) +
                                              " image exceeds a binding of the device");
  BoundSpan grey = bind_texels(ctx.device, args.ref_grey.sub(0, plane), VK_FORMAT_R32_SFLOAT);
  BoundSpan quads = bind_texels(ctx.device, args.source_quads.sub(0, 4 * src_plane), VK_FORMAT_R32G32B32A32_SFLOAT);
  // Unread unless geometric: any R32F texel binding will do.
  BoundSpan depth =
      args.geometric ? bind_texels(ctx.device, args.source_depth.sub(0, src_plane), VK_FORMAT_R32_SFLOAT) : grey;
  BoundSpan geometry =
      bind_float4s(ctx.device, args.geometry.sub(0, 24 * static_cast<size_t>(args.sources)), false, "patchmatch");
  BoundSpan hyp =
      bind_float4s(ctx.device, args.hypotheses.sub(0, 4 * plane), args.mode != PatchMatchMode::Score, "patchmatch");
  BoundSpan costs = bind_span(ctx.device, args.costs.sub(0, plane), true);
  const auto& k = args.inverse_intrinsics;
  const shaders::patchmatch::Params pc{.kinv0 = inverse_intrinsics_row(k, 0),
                                       .kinv1 = inverse_intrinsics_row(k, 1),
                                       .ref_base = grey.base,
                                       .quad_base = quads.base,
                                       .depth_base = depth.base,
                                       .geo_base = geometry.base,
                                       .hyp_base = hyp.base,
                                       .cost_base = costs.base,
                                       .h = args.h,
                                       .w = args.w,
                                       .sources = args.sources,
                                       .best = args.best,
                                       .parity = args.parity,
                                       .iteration = args.iteration,
                                       .geometric = args.geometric ? 1 : 0,
                                       .view_selection = args.view_selection ? 1 : 0,
                                       .seed = args.seed,
                                       .min_depth = args.min_depth,
                                       .max_depth = args.max_depth,
                                       .perturbation = args.perturbation};
  const vk::BufferBinding bindings[] = {grey.binding,     quads.binding, depth.binding,
                                        geometry.binding, hyp.binding,   costs.binding};
  const uint32_t columns = args.mode == PatchMatchMode::Update ? div_up(args.w, 2) : static_cast<uint32_t>(args.w);
  ctx.recorder.dispatch(ctx.pipelines.get<shaders::patchmatch>({.MODE = static_cast<int32_t>(args.mode)}), bindings, pc,
                        columns, args.h, 1);
}

}  // namespace vkdps::ops
