#version 450
// The two pointwise steps of the guided filter (He et al.) applied to cost slices p with the
// reference image I as guide, as in Rhemann et al.'s cost-volume filtering:
//   STAGE 0 (coefficients): a = (mean(I p) - mean(I) mean(p)) / (var(I) + eps), b = mean(p) - a mean(I)
//   STAGE 1 (output):       q = mean(a) I + mean(b)
// Inputs in1/in2 are mean(p)/mean(Ip) in stage 0 and mean(a)/mean(b) in stage 1; out1/out2 are
// a/b in stage 0 (out2 unused in stage 1). stats holds mean(I) then var(I), one plane each.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int STAGE = 0;

layout(std430, binding = 0) readonly buffer In1 { float in1[]; };
layout(std430, binding = 1) readonly buffer In2 { float in2[]; };
layout(std430, binding = 2) readonly buffer Stats { float stats[]; };  // guide, mean(I), var(I)
layout(std430, binding = 3) writeonly buffer Out1 { float out1[]; };
layout(std430, binding = 4) writeonly buffer Out2 { float out2[]; };

layout(push_constant) uniform Params {
  uint in1_base, in2_base, stats_base, out1_base, out2_base;
  int h, w, planes;
  float eps;
} p;

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y), k = int(gl_GlobalInvocationID.z);
  if (x >= p.w || y >= p.h || k >= p.planes) return;
  uint plane = uint(p.h * p.w);
  uint pix = uint(y * p.w + x);
  uint i = uint(k) * plane + pix;
  if (STAGE == 0) {
    float mean_i = stats[p.stats_base + plane + pix], var_i = stats[p.stats_base + 2u * plane + pix];
    float mean_p = in1[p.in1_base + i], mean_ip = in2[p.in2_base + i];
    float a = (mean_ip - mean_i * mean_p) / (var_i + p.eps);
    out1[p.out1_base + i] = a;
    out2[p.out2_base + i] = mean_p - a * mean_i;
  } else {
    float guide = stats[p.stats_base + pix];
    out1[p.out1_base + i] = in1[p.in1_base + i] * guide + in2[p.in2_base + i];
  }
}
