// Stores denormal results as zero. lavapipe runs shaders with the CPU's denormal handling on
// (it offers no flush-to-zero float controls), where arithmetic on denormal inputs is much
// slower (bench/README.md); a deep ReLU network's activations can decay into that range. The
// values lost are below 1.2e-38. Included by the conv shaders for their stores.
float flush_denormal(float v) { return abs(v) < 1.17549435e-38 ? 0.0 : v; }
vec4 flush_denormal(vec4 v) { return mix(v, vec4(0.0), lessThan(abs(v), vec4(1.17549435e-38))); }
