#version 450
// PatchMatch's planes carried from one level of a view to the next finer one
// (net::upsample_hypotheses is its CPU reference): each fine pixel takes the plane of its nearest
// coarse pixel, cy = floor((y + 1/2) coarse_h / fine_h) (in integers, so that both sides pick the
// same one), with its depth where the fine pixel's own ray meets that plane; where the ray misses
// it or the depth leaves the range, the coarse depth clamped to the range.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Coarse { vec4 coarse[]; };  // [coarse_h][coarse_w] (nx, ny, nz, depth)
layout(std430, binding = 1) writeonly buffer Fine { vec4 fine[]; };     // [fine_h][fine_w]

layout(push_constant) uniform Params {
  vec4 coarse_kinv0, coarse_kinv1;  // the first two rows of each level's K^-1 (the third is 0 0 1)
  vec4 fine_kinv0, fine_kinv1;
  uint coarse_base, fine_base;
  int coarse_h, coarse_w, fine_h, fine_w;
  float min_depth, max_depth;
} p;

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
  if (x >= p.fine_w || y >= p.fine_h) return;
  int cx = min((2 * x + 1) * p.coarse_w / (2 * p.fine_w), p.coarse_w - 1);
  int cy = min((2 * y + 1) * p.coarse_h / (2 * p.fine_h), p.coarse_h - 1);
  vec4 h = coarse[p.coarse_base + uint(cy * p.coarse_w + cx)];
  // The coarse pixel's point, and where this pixel's ray meets its plane.
  float px = h.w * (p.coarse_kinv0.x * float(cx) + p.coarse_kinv0.y * float(cy) + p.coarse_kinv0.z);
  float py = h.w * (p.coarse_kinv1.x * float(cx) + p.coarse_kinv1.y * float(cy) + p.coarse_kinv1.z);
  float offset = h.x * px + h.y * py + h.z * h.w;
  float rx = p.fine_kinv0.x * float(x) + p.fine_kinv0.y * float(y) + p.fine_kinv0.z;
  float ry = p.fine_kinv1.x * float(x) + p.fine_kinv1.y * float(y) + p.fine_kinv1.z;
  float along = h.x * rx + h.y * ry + h.z;
  float depth = along < 0.0 ? offset / along : h.w;
  if (!(depth >= p.min_depth && depth <= p.max_depth)) depth = clamp(h.w, p.min_depth, p.max_depth);
  fine[p.fine_base + uint(y * p.fine_w + x)] = vec4(h.xyz, depth);
}
