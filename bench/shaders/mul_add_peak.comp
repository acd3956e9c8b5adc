#version 450
#extension GL_EXT_control_flow_attributes : require
// The device's own arithmetic ceiling for the conv kernels' kind of work: float multiply-adds
// with no memory traffic. On lavapipe each `a * b + c` compiles to a multiply and an add, so
// this is the mul+add ceiling a conv shader can reach there, not the CPU's fused
// multiply-add peak (bench/cpu_peak.cpp measures that one).
//
// CHAINS independent pairs of vec4s, each step x = x * y + c, y = y * x + c: every operand
// is a loop-carried value, so no compiler can fold steps together (lavapipe's LLVM reassociates
// float arithmetic, so a chain a = a * m + c of constants m, c would run faster than the CPU
// can multiply: bench/README.md). From small starts the pairs converge to r = r * r + c.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(constant_id = 0) const int CHAINS = 4;
layout(constant_id = 1) const int UNROLL = 16;

layout(std430, binding = 0) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  int iterations;  // of the unrolled body
  float c;
} p;

void main() {
  const uint i = gl_GlobalInvocationID.x;
  vec4 a[CHAINS], b[CHAINS];
  [[unroll]] for (int k = 0; k < CHAINS; ++k) {
    a[k] = vec4(0.001 * float(i % 64u), 0.01, 0.02, 0.03) + 0.001 * float(k);
    b[k] = vec4(0.05, 0.04, 0.03, 0.02) - 0.001 * float(k);
  }
  for (int it = 0; it < p.iterations; ++it)
    [[unroll]] for (int u = 0; u < UNROLL; ++u)
      [[unroll]] for (int k = 0; k < CHAINS; ++k) {
        a[k] = a[k] * b[k] + p.c;
        b[k] = b[k] * a[k] + p.c;
      }
  vec4 sum = vec4(0.0);
  [[unroll]] for (int k = 0; k < CHAINS; ++k) sum += a[k] + b[k];
  y[i] = sum.x + sum.y + sum.z + sum.w;
}
