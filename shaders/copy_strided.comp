#version 450
// Strided block copy: dst[dst_base + n * dst_stride + i] = src[src_base + n * src_stride + i]
// for i < count, n < batches. A source stride of 0 broadcasts one block into every batch
// (used to place the reference features next to each label's cost slice).
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Source { float src[]; };
layout(std430, binding = 1) writeonly buffer Destination { float dst[]; };

layout(push_constant) uniform Params {
  uint src_base, dst_base;
  uint count, src_stride, dst_stride;
} p;

void main() {
  uint i = gl_GlobalInvocationID.x;
  uint n = gl_GlobalInvocationID.y;
  if (i >= p.count) return;
  dst[p.dst_base + n * p.dst_stride + i] = src[p.src_base + n * p.src_stride + i];
}
