#version 450
// Counts the NaNs and infinities among x[x_base .. x_base + count) into
// counts[counts_base + slot] (atomically, so the counts of several dispatches
// add up): the forward's finiteness check at the end of each stage.
// isnan/isinf are taken on the value's bits, which no compiler's fast-math
// folding can assume away: an exponent of all ones.
layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(std430, binding = 0) readonly buffer Values { float x[]; };
layout(std430, binding = 1) buffer Counts { uint counts[]; };

layout(push_constant) uniform Params {
  uint x_base, count;
  uint counts_base, slot;
} p;

const uint kPerInvocation = 64;

void main() {
  const uint first = gl_GlobalInvocationID.x * kPerInvocation;
  uint found = 0;
  for (uint i = first; i < min(first + kPerInvocation, p.count); ++i)
    found += (floatBitsToUint(x[p.x_base + i]) & 0x7f800000u) == 0x7f800000u ? 1u : 0u;
  if (found != 0) atomicAdd(counts[p.counts_base + p.slot], found);
}
