#version 450
// Photometric matching cost of a classical plane sweep: per pixel and label, 1 - ZNCC between the
// reference image and the warped source image over a (2r+1)^2 window, accumulated over source
// views: cost = accumulate ? cost + weight * c : weight * c. Images carry an offset of +1 so that
// the warp's exact 0 marks samples that fell outside the source image; a window with fewer than
// half of its samples valid, or with no texture, gets the neutral cost 1 (ZNCC 0).
//
// Each invocation computes RUN consecutive pixels of a row: it sums the window's statistics per
// column once (RUN + 2r columns), then each pixel's window adds 2r + 1 of those column sums. That
// reads every sample once per run instead of once per pixel (about 4x fewer loads at r = 5) and,
// adding sums only, keeps the precision of the direct window sum.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

// Constants the host reads from the generated header and never sets (the shader's
// geometry, stated here once): specialization constants only so that they have names.
layout(constant_id = 0) const int RUN = 8;
layout(constant_id = 1) const int MAX_RADIUS = 8;  // the largest window radius
const int MAX_COLUMNS = RUN + 2 * MAX_RADIUS;

layout(std430, binding = 0) readonly buffer Reference { float ref_img[]; };
layout(std430, binding = 1) readonly buffer Warped { float warped[]; };  // [labels][h][w]
layout(std430, binding = 2) buffer Cost { float cost[]; };               // [labels][h][w]

layout(push_constant) uniform Params {
  uint ref_base, warped_base, cost_base;
  int h, w, labels, radius, accumulate;
  float weight;
} p;

void main() {
  int x0 = int(gl_GlobalInvocationID.x) * RUN, y = int(gl_GlobalInvocationID.y), l = int(gl_GlobalInvocationID.z);
  if (x0 >= p.w || y >= p.h || l >= p.labels) return;
  uint plane = uint(p.h * p.w);
  uint label_base = p.warped_base + uint(l) * plane;
  int r = p.radius;
  int y_first = max(y - r, 0), y_last = min(y + r, p.h - 1);
  // Column c covers x = x0 - r + c. Sums are taken about 1.5, the middle of the offset
  // intensity range, to limit cancellation.
  float col_i[MAX_COLUMNS], col_w[MAX_COLUMNS], col_ii[MAX_COLUMNS], col_ww[MAX_COLUMNS], col_iw[MAX_COLUMNS];
  int col_valid[MAX_COLUMNS];
  int columns = RUN + 2 * r;
  for (int c = 0; c < columns; ++c) {
    int xx = x0 - r + c;
    float si = 0.0, sw = 0.0, sii = 0.0, sww = 0.0, siw = 0.0;
    int valid = 0;
    if (xx >= 0 && xx < p.w) {
      for (int yy = y_first; yy <= y_last; ++yy) {
        float wv = warped[label_base + uint(yy * p.w + xx)];
        if (wv < 0.5) continue;
        float iv = ref_img[p.ref_base + uint(yy * p.w + xx)] - 1.5;
        wv -= 1.5;
        si += iv; sw += wv; sii += iv * iv; sww += wv * wv; siw += iv * wv;
        ++valid;
      }
    }
    col_i[c] = si; col_w[c] = sw; col_ii[c] = sii; col_ww[c] = sww; col_iw[c] = siw;
    col_valid[c] = valid;
  }
  for (int k = 0; k < RUN; ++k) {
    int x = x0 + k;
    if (x >= p.w) break;
    int x_first = max(x - r, 0), x_last = min(x + r, p.w - 1);
    int total = (x_last - x_first + 1) * (y_last - y_first + 1);
    float si = 0.0, sw = 0.0, sii = 0.0, sww = 0.0, siw = 0.0;
    int valid = 0;
    for (int c = x_first - (x0 - r); c <= x_last - (x0 - r); ++c) {
      si += col_i[c]; sw += col_w[c]; sii += col_ii[c]; sww += col_ww[c]; siw += col_iw[c];
      valid += col_valid[c];
    }
    float c = 1.0;
    if (2 * valid >= total) {
      float n = float(valid);
      float var_i = sii - si * si / n, var_w = sww - sw * sw / n, cov = siw - si * sw / n;
      // The variance floor (about 0.01 grey levels of texture per sample) keeps flat regions neutral.
      float floor_var = n * 1e-4;
      c = 1.0 - cov / sqrt(max(var_i, floor_var) * max(var_w, floor_var));
    }
    uint o = p.cost_base + uint(l) * plane + uint(y * p.w + x);
    cost[o] = (p.accumulate != 0 ? cost[o] : 0.0) + p.weight * c;
  }
}
