#version 450
// A test shader whose interface has every kind the generated headers support
// (cmake/EmbedShaders.cmake): int, uint, float and bool specialization
// constants, and scalar, vec2 and vec4 push constants at std430 offsets with
// tail padding. Each invocation writes one value that depends on all of them.
layout(local_size_x = 4, local_size_y = 2, local_size_z = 1) in;

layout(constant_id = 0) const int SIGNED = -3;
layout(constant_id = 1) const uint UNSIGNED = 7u;
layout(constant_id = 2) const float SCALE = 0.1;
layout(constant_id = 3) const bool FLAG = true;

layout(std430, binding = 0) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Probe {
  uint base;
  vec2 offset;   // at 8
  vec4 weights;  // at 16
  int count;     // at 32
  float bias;    // at 36; the block is 40 bytes, a C++ struct with a vec4 48
} p;

void main() {
  const uint i = gl_GlobalInvocationID.y * 4u + gl_GlobalInvocationID.x;
  if (i >= uint(p.count)) return;
  const float f = float(i);
  y[p.base + i] = float(SIGNED) + float(UNSIGNED) * SCALE + (FLAG ? 100.0 : 0.0) + p.offset.x + 2.0 * p.offset.y +
                  dot(p.weights, vec4(1.0, f, f * f, f * f * f)) + p.bias;
}
