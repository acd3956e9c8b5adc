// The CPU's own fused-multiply-add peak, from a C loop: the physical limit that
// PyTorch's oneDNN and ONNX Runtime's MLAS kernels approach on a CPU, against which
// vkdps-bench sets lavapipe's rates (lavapipe itself never emits an FMA).
#pragma once

#include <string>

namespace vkdps::bench {

struct CpuPeak {
  std::string isa;  // "avx512f" (512-bit FMA), "avx2+fma" (256-bit) or "" (neither: not measured)
  int threads = 0;
  double gflops = 0;  // 2 FLOP per lane per FMA, all threads together
};

// Runs `threads` threads of independent FMA chains for about `seconds` and checks
// that each converged where the arithmetic says; throws std::runtime_error if not.
CpuPeak measure_cpu_fma_peak(int threads, double seconds);

}  // namespace vkdps::bench
