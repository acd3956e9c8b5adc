#version 450
// Photometric matching cost of a classical plane sweep: per pixel and label, 1 - ZNCC between the
// reference image and the warped source image over a (2r+1)^2 window, accumulated over source
// views: cost = accumulate ? cost + weight * c : weight * c. Images carry an offset of +1 so that
// the warp's exact 0 marks samples that fell outside the source image; a window with fewer than
// half of its samples valid, or with no texture, gets the neutral cost 1 (ZNCC 0).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Reference { float ref_img[]; };
layout(std430, binding = 1) readonly buffer Warped { float warped[]; };  // [labels][h][w]
layout(std430, binding = 2) buffer Cost { float cost[]; };               // [labels][h][w]

layout(push_constant) uniform Params {
  uint ref_base, warped_base, cost_base;
  int h, w, labels, radius, accumulate;
  float weight;
} p;

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y), l = int(gl_GlobalInvocationID.z);
  if (x >= p.w || y >= p.h || l >= p.labels) return;
  uint plane = uint(p.h * p.w);
  uint label_base = p.warped_base + uint(l) * plane;
  // Sums are taken about 1.5, the middle of the offset intensity range, to limit cancellation.
  float si = 0.0, sw = 0.0, sii = 0.0, sww = 0.0, siw = 0.0;
  int valid = 0, total = 0;
  for (int dy = -p.radius; dy <= p.radius; ++dy) {
    int yy = y + dy;
    if (yy < 0 || yy >= p.h) continue;
    for (int dx = -p.radius; dx <= p.radius; ++dx) {
      int xx = x + dx;
      if (xx < 0 || xx >= p.w) continue;
      ++total;
      float wv = warped[label_base + uint(yy * p.w + xx)];
      if (wv < 0.5) continue;
      float iv = ref_img[p.ref_base + uint(yy * p.w + xx)] - 1.5;
      wv -= 1.5;
      si += iv; sw += wv; sii += iv * iv; sww += wv * wv; siw += iv * wv;
      ++valid;
    }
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
