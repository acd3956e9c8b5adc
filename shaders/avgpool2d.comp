#version 450
// Average pooling with kernel = stride = K, no padding, floor mode: out = floor(in / K).
// Sums in fp32 whatever the storage, so 32x32 windows cannot overflow (ncnn #2697).
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base;
  int channels, in_h, in_w, out_h, out_w, kernel;
} p;

void main() {
  int ox = int(gl_GlobalInvocationID.x);
  int oy = int(gl_GlobalInvocationID.y);
  int c = int(gl_GlobalInvocationID.z);
  if (ox >= p.out_w || oy >= p.out_h || c >= p.channels) return;
  uint plane = p.in_base + uint(c * p.in_h * p.in_w);
  float sum = 0.0;
  for (int ky = 0; ky < p.kernel; ++ky) {
    uint row = plane + uint((oy * p.kernel + ky) * p.in_w + ox * p.kernel);
    for (int kx = 0; kx < p.kernel; ++kx) sum += x[row + uint(kx)];
  }
  y[p.out_base + uint((c * p.out_h + oy) * p.out_w + ox)] = sum / float(p.kernel * p.kernel);
}
