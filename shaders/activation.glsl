// ReLU and LeakyReLU(0.1) as PyTorch computes them: a NaN stays NaN. GLSL's
// max() returns the other operand for a NaN (LLVM's maxnum), which turned a
// forward that overflowed into zeros and a plausible-looking map; with NaN
// kept, DpsnetVulkan's finiteness checks name the stage where it happened.
vec4 relu(vec4 v) { return mix(v, vec4(0.0), lessThan(v, vec4(0.0))); }
float relu(float v) { return v < 0.0 ? 0.0 : v; }
vec4 leaky_relu(vec4 v) { return mix(v * 0.1, v, greaterThanEqual(v, vec4(0.0))); }
float leaky_relu(float v) { return v >= 0.0 ? v : v * 0.1; }
