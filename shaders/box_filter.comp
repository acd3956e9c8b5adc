#version 450
// One pass of a separable box filter over a batch of planes, normalised by the number of
// in-image pixels in the window (so borders are not darkened). Pass 0 filters along x and may
// first multiply each input by a guide plane (giving box(I * p) for the guided filter); pass 1
// filters along y and divides by the window's in-image area.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int VERTICAL = 0;
layout(constant_id = 1) const int MULTIPLY_BY_GUIDE = 0;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Guide { float guide[]; };
layout(std430, binding = 2) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  uint in_base, guide_base, out_base;
  int h, w, planes, radius;
} p;

void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), plane_index = int(gl_GlobalInvocationID.z);
  if (ox >= p.w || oy >= p.h || plane_index >= p.planes) return;
  uint plane = uint(p.h * p.w);
  uint base = p.in_base + uint(plane_index) * plane;
  float sum = 0.0;
  if (VERTICAL == 0) {
    int x0 = max(ox - p.radius, 0), x1 = min(ox + p.radius, p.w - 1);
    for (int xx = x0; xx <= x1; ++xx) {
      float v = x[base + uint(oy * p.w + xx)];
      if (MULTIPLY_BY_GUIDE != 0) v *= guide[p.guide_base + uint(oy * p.w + xx)];
      sum += v;
    }
  } else {
    int y0 = max(oy - p.radius, 0), y1 = min(oy + p.radius, p.h - 1);
    for (int yy = y0; yy <= y1; ++yy) sum += x[base + uint(yy * p.w + ox)];
    int nx = min(ox + p.radius, p.w - 1) - max(ox - p.radius, 0) + 1;
    sum /= float(nx * (y1 - y0 + 1));
  }
  y[p.out_base + uint(plane_index) * plane + uint(oy * p.w + ox)] = sum;
}
