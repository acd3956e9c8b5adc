#version 450
// The first half of PatchMatch's fill (net::fill_unmatched is its CPU reference): for each pixel
// and each direction (left, right, up, down: gl_GlobalInvocationID.y), the nearest matched pixel
// along it that lies FILL_INSET pixels inside a run of matched ones (-1 for none), found by one
// invocation per row or column walking it. A pixel is matched where its plane is valid (cost below
// max_cost) and its confidence, 1 - cost clamped to [0, 1], is at least the threshold.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int FILL_INSET = 3;  // the first pixels of a run border what nothing matches, and are matched worst

layout(std430, binding = 0) readonly buffer Planes { vec4 planes[]; };  // [h][w] (nx, ny, nz, depth)
layout(std430, binding = 1) readonly buffer Costs { float cost[]; };    // [h][w]
layout(std430, binding = 2) writeonly buffer Nearest { int nearest[]; };  // [direction][h][w]

layout(push_constant) uniform Params {
  uint plane_base, cost_base, nearest_base;
  int h, w;
  float below_confidence, max_cost;
} p;

bool matched(int i) {
  float c = cost[p.cost_base + uint(i)];
  return c < p.max_cost && planes[p.plane_base + uint(i)].w > 0.0 && clamp(1.0 - c, 0.0, 1.0) >= p.below_confidence;
}

void main() {
  int line = int(gl_GlobalInvocationID.x), direction = int(gl_GlobalInvocationID.y);
  bool row = direction < 2;
  if (line >= (row ? p.h : p.w)) return;
  int count = row ? p.w : p.h;
  int stride = row ? 1 : p.w;
  int first = row ? line * p.w : line;
  if (direction % 2 == 1) {  // right and down walk back from the far end
    first += (count - 1) * stride;
    stride = -stride;
  }
  uint out_base = p.nearest_base + uint(direction * p.h * p.w);
  int candidate = -1, run = 0;
  for (int s = 0; s < count; ++s) {
    int i = first + s * stride;
    run = matched(i) ? run + 1 : 0;
    if (run > FILL_INSET) candidate = i - FILL_INSET * stride;
    nearest[out_base + uint(i)] = candidate;
  }
}
