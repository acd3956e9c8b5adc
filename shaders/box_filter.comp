#version 450
// One pass of a separable box filter over a batch of planes, normalised by the number of
// in-image pixels in the window (so borders are not darkened). Pass 0 filters along x and may
// first multiply each input by a guide plane (giving box(I * p) for the guided filter); pass 1
// filters along y and divides by the window's in-image area.
//
// Each invocation computes RUN consecutive outputs along the pass's direction from one prefix
// sum over the RUN + 2r samples they need: every sample is read once per run, not once per
// output (about 4x fewer loads at r = 15), and each output is one difference of prefix sums of
// about the window's magnitude, as precise as summing the window directly.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int VERTICAL = 0;
layout(constant_id = 1) const int MULTIPLY_BY_GUIDE = 0;

// Constants the host reads from the generated header and never sets (the shader's
// geometry, stated here once): specialization constants only so that they have names.
layout(constant_id = 2) const int RUN = 8;
layout(constant_id = 3) const int MAX_RADIUS = 16;  // the largest radius
const int MAX_SPAN = RUN + 2 * MAX_RADIUS;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Guide { float guide[]; };
layout(std430, binding = 2) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  uint in_base, guide_base, out_base;
  int h, w, planes, radius;
} p;

void main() {
  int plane_index = int(gl_GlobalInvocationID.z);
  // The line (a row in pass 0, a column in pass 1) and the run's first position along it.
  int line = VERTICAL == 0 ? int(gl_GlobalInvocationID.y) : int(gl_GlobalInvocationID.x);
  int first = (VERTICAL == 0 ? int(gl_GlobalInvocationID.x) : int(gl_GlobalInvocationID.y)) * RUN;
  int length = VERTICAL == 0 ? p.w : p.h, lines = VERTICAL == 0 ? p.h : p.w;
  if (first >= length || line >= lines || plane_index >= p.planes) return;
  uint plane = uint(p.h * p.w);
  uint base = p.in_base + uint(plane_index) * plane;
  // Pixel index of position k on the line.
  int step = VERTICAL == 0 ? 1 : p.w;
  int origin = VERTICAL == 0 ? line * p.w : line;

  int lo = max(first - p.radius, 0), hi = min(first + RUN - 1 + p.radius, length - 1);
  float prefix[MAX_SPAN + 1];
  prefix[0] = 0.0;
  for (int k = lo; k <= hi; ++k) {
    int pixel = origin + k * step;
    float v = x[base + uint(pixel)];
    if (MULTIPLY_BY_GUIDE != 0) v *= guide[p.guide_base + uint(pixel)];
    prefix[k - lo + 1] = prefix[k - lo] + v;
  }
  for (int j = 0; j < RUN; ++j) {
    int o = first + j;
    if (o >= length) break;
    int a = max(o - p.radius, 0), b = min(o + p.radius, length - 1);
    float sum = prefix[b - lo + 1] - prefix[a - lo];
    if (VERTICAL != 0) {
      int nx = min(line + p.radius, p.w - 1) - max(line - p.radius, 0) + 1;
      sum /= float(nx * (b - a + 1));
    }
    y[p.out_base + uint(plane_index) * plane + uint(origin + o * step)] = sum;
  }
}
