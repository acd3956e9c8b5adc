#version 450
#extension GL_EXT_samplerless_texture_functions : require
// Depth from a label-major cost volume [L][h][w]: bilinear upsampling of every label slice to
// H x W (align_corners = false), softmax over labels (max subtracted first), expected label
// e = sum_i i * p_i, depth = L * min_depth / (e + 1e-16). With h = H and w = W the resize is
// the identity, so this is also the plain softmax / soft-argmin op. Values are multiplied by
// value_scale first (1 for DPSNet; a negative sharpness for a classical cost, where low is good).
//
// With peak, the expected label is replaced by the best label refined by a parabola through its
// value and its two neighbours' (the classic method: its softmax is nearly one-hot, so the
// soft-argmin would be stuck on the labels, which lie a few percent of the depth apart).
//
// With write_confidence, also the confidence of that depth as MVSNet defines its probability
// map: the softmax mass of the four labels floor(e) - 1 .. floor(e) + 2 around the expected
// label (those outside 0..L-1 count as 0). A sharp, unimodal distribution gives ~1; a flat or
// multi-modal one, where the soft-argmin averages unrelated depths, gives little.
//
// With far_limit > 0, vkdps::mask_invalid_depth's rule: a depth not in (0, far_limit] (NaN
// and infinities included: far_limit is finite) is written as 0 and its confidence as 0, so
// the device copies of the depth are masked as the host results are. 0: the raw depth.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// A texel buffer: one gather a fetch on lavapipe, where a storage buffer is read lane by lane
// (bench/README.md).
layout(binding = 0) uniform textureBuffer cost;  // R32F
layout(std430, binding = 1) writeonly buffer Depth { float depth[]; };
// Bound to the depth buffer itself when write_confidence is 0 (never written then).
layout(std430, binding = 2) writeonly buffer Confidence { float confidence[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base, confidence_base;
  int labels, in_h, in_w, out_h, out_w;
  float scale_y, scale_x;
  float min_depth;
  float value_scale;
  int write_confidence;
  int peak;
  float far_limit;
} p;

float value_at(int l, uint i00, uint i01, uint i10, uint i11, float w00, float w01, float w10, float w11, uint plane) {
  uint b = p.in_base + uint(l) * plane;
  return p.value_scale * (w00 * texelFetch(cost, int(b + i00)).r + w01 * texelFetch(cost, int(b + i01)).r +
                          w10 * texelFetch(cost, int(b + i10)).r + w11 * texelFetch(cost, int(b + i11)).r);
}

void main() {
  int ox = int(gl_GlobalInvocationID.x);
  int oy = int(gl_GlobalInvocationID.y);
  if (ox >= p.out_w || oy >= p.out_h) return;
  float sy = max((float(oy) + 0.5) * p.scale_y - 0.5, 0.0);
  float sx = max((float(ox) + 0.5) * p.scale_x - 0.5, 0.0);
  int y0 = int(sy), x0 = int(sx);
  int y1 = min(y0 + 1, p.in_h - 1), x1 = min(x0 + 1, p.in_w - 1);
  float ly = sy - float(y0), lx = sx - float(x0);
  float w00 = (1.0 - ly) * (1.0 - lx), w01 = (1.0 - ly) * lx, w10 = ly * (1.0 - lx), w11 = ly * lx;
  uint i00 = uint(y0 * p.in_w + x0), i01 = uint(y0 * p.in_w + x1);
  uint i10 = uint(y1 * p.in_w + x0), i11 = uint(y1 * p.in_w + x1);
  uint plane = uint(p.in_h * p.in_w);

  float best = -3.402823e38;
  int best_label = 0;
  for (int l = 0; l < p.labels; ++l) {
    float v = value_at(l, i00, i01, i10, i11, w00, w01, w10, w11, plane);
    if (v > best) {
      best = v;
      best_label = l;
    }
  }
  float total = 0.0, weighted = 0.0;
  for (int l = 0; l < p.labels; ++l) {
    float v = value_at(l, i00, i01, i10, i11, w00, w01, w10, w11, plane);
    float e = exp(v - best);
    total += e;
    weighted += float(l) * e;
  }
  float expected = weighted / total;
  if (p.peak != 0) {
    expected = float(best_label);
    if (best_label > 0 && best_label < p.labels - 1) {
      float below = value_at(best_label - 1, i00, i01, i10, i11, w00, w01, w10, w11, plane);
      float above = value_at(best_label + 1, i00, i01, i10, i11, w00, w01, w10, w11, plane);
      float curvature = below - 2.0 * best + above;
      if (curvature < 0.0) expected += clamp(0.5 * (below - above) / curvature, -0.5, 0.5);
    }
  }
  uint out_index = uint(oy * p.out_w + ox);
  float d = float(p.labels) * p.min_depth / (expected + 1e-16);
  bool masked = p.far_limit > 0.0 && !(d > 0.0 && d <= p.far_limit);
  depth[p.out_base + out_index] = masked ? 0.0 : d;
  if (p.write_confidence != 0) {
    int centre = int(floor(expected));
    float mass = 0.0;
    for (int l = max(centre - 1, 0); l <= min(centre + 2, p.labels - 1); ++l)
      mass += exp(value_at(l, i00, i01, i10, i11, w00, w01, w10, w11, plane) - best);
    confidence[p.confidence_base + out_index] = masked ? 0.0 : mass / total;
  }
}
