// CPU reference implementations of every op, written for clarity: the oracle
// the Vulkan shaders are tested against, and the building blocks of the CPU
// reference network. Convolutions use im2col + Eigen's GEMM so the whole
// network stays fast enough to run in tests.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "ops/activation.hpp"

namespace vkdps::reference {

using ops::Activation;

struct Epilogue {
  const float* bias = nullptr;   // per output channel, or null
  const float* scale = nullptr;  // per output channel (folded BN), or null
  const float* shift = nullptr;  // per output channel (folded BN), or null
  Activation activation = Activation::None;
  const float* residual = nullptr;  // added after the activation, same layout as the output
};

// The activation the conv shaders apply (LeakyReLU's slope 0.1).
float activate(float v, Activation activation);

// y = act(v + map) per element, map repeating every map_count values: a residual added before
// the activation (the other part of a conv whose input channels were split); `v` is the conv's
// output with its epilogue but without the activation.
std::vector<float> add_then_activate(std::vector<float> v, const float* map, size_t map_count, Activation activation);

// input [n][c][h][w], weights [oc][c][k][k]; returns [n][oc][oh][ow].
std::vector<float> conv2d(const float* input, int n, int c, int h, int w, const float* weights, int oc, int kernel,
                          int stride, int dilation, int padding, const Epilogue& epilogue);

// Label-major input [d][c][h][w], weights [oc][c][3][3][3], padding 1;
// returns [d][oc][h][w].
std::vector<float> conv3d(const float* input, int d, int c, int h, int w, const float* weights, int oc,
                          const Epilogue& epilogue);

// [c][h][w] -> [c][h/k][w/k], floor mode.
std::vector<float> avgpool2d(const float* input, int c, int h, int w, int kernel);

// [c][h][w] -> [c][oh][ow], align_corners = false.
std::vector<float> upsample_bilinear(const float* input, int c, int h, int w, int oh, int ow);

// DPSNet's plane sweep, written directly from its definition: for label i at
// depth d = L*dmin/(i+1e-16), X = d K_ref^-1 [x y 1], p = K_src (R X + t).
// Returns the label-major volume [labels][c_ref + c_src][h][w]. K, R row-major.
std::vector<float> plane_sweep(const float* reference, int c_ref, const float* source, int c_src, int h, int w,
                               int labels, float min_depth, const std::array<double, 9>& K_ref,
                               const std::array<double, 9>& K_src, const std::array<double, 9>& R,
                               const std::array<double, 3>& t);

// Cost [labels][h][w] -> depth [oh][ow]: bilinear upsampling per label
// (align_corners = false), softmax over labels, expected label, L*dmin/(e+1e-16).
// With `confidence`, also the softmax mass of labels floor(e) - 1 .. floor(e) + 2
// per output pixel (MVSNet's probability map). With `peak`, the best label
// refined by a parabola through it and its neighbours replaces e. With far_limit > 0,
// depth and confidence are 0 where the depth is not finite and positive or exceeds
// far_limit (vkdps::mask_invalid_depth's rule).
std::vector<float> depth_regression(const float* cost, int labels, int h, int w, int oh, int ow, float min_depth,
                                    float value_scale = 1.0f, std::vector<float>* confidence = nullptr,
                                    bool peak = false, float far_limit = 0);

// RGBA8 words (R in the low byte, as VK_FORMAT_R8G8B8A8 stores them) -> planar
// RGB [3][count] normalised as DPSNet's input, (v / 255 - 0.5) / 0.5; alpha ignored.
std::vector<float> unpack_rgba8(const uint32_t* pixels, size_t count);

// dst[n * dst_stride + i] = src[n * src_stride + i] for i < count, n < batches,
// applied to a copy of `dst` (elements it does not reach keep their values).
std::vector<float> copy_strided(const float* src, std::vector<float> dst, size_t count, size_t batches,
                                size_t src_stride, size_t dst_stride);

// The NaNs and infinities among x[0 .. n).
size_t count_nonfinite(const float* x, size_t n);

// 1 - ZNCC of reference and warped [labels][h][w] over a (2r+1)^2 window, as
// zncc_cost.comp defines it (intensities offset by +1; warped 0 = invalid).
std::vector<float> zncc_cost(const float* reference, const float* warped, int labels, int h, int w, int radius);

// Box mean of radius r of each of `planes` planes, normalised by the in-image window area.
std::vector<float> box_filter(const float* input, int planes, int h, int w, int radius);

// Guided filter (He et al.) of each plane of p with guide I: q = mean(a) I + mean(b).
std::vector<float> guided_filter(const float* p, int planes, const float* guide, int h, int w, int radius, float eps);

}  // namespace vkdps::reference
