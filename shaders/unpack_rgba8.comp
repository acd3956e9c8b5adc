#version 450
// RGBA8 pixels (one uint per pixel, R in the low byte, as VkFormat R8G8B8A8 stores them)
// -> DPSNet's normalised planar RGB, (v / 255 - 0.5) / 0.5, alpha ignored. Every image
// reaches the network through this op, from host memory or from an application's
// VkImage / VkBuffer, so all paths give bit-identical inputs.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Pixels { uint pixels[]; };
layout(std430, binding = 1) writeonly buffer Planes { float planes[]; };

layout(push_constant) uniform Params {
  uint in_base, out_base;
  uint count;  // pixels
} p;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  uint rgba = pixels[p.in_base + i];
  // The same float operations as the reference: (float(v) / 255 - 0.5) / 0.5.
  for (uint c = 0u; c < 3u; ++c) {
    float v = float((rgba >> (8u * c)) & 0xffu) / 255.0;
    planes[p.out_base + c * p.count + i] = (v - 0.5) / 0.5;
  }
}
