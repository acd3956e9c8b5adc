#include "cpu_peak.hpp"

#include <immintrin.h>

#include <chrono>
#include <cmath>
#include <stdexcept>
#include <thread>
#include <vector>

namespace vkdps::bench {
namespace {

// Enough independent chains to cover the FMA latency (4 cycles) on two FMA ports, but
// within the 16 (AVX2) or 32 (AVX-512) vector registers.
constexpr int kChains512 = 16;
constexpr int kChains256 = 12;
constexpr float kM = 0.999f, kC = 0.001f;

// Chain k starts at start + 0.01 k and takes `steps` FMAs a = a * kM + kC, which converge to
// the fixed point kC / (1 - kM) = 1; returns the largest lane.
__attribute__((target("avx512f"))) float chains512(long steps, float start) {
  __m512 acc[kChains512];
  for (int k = 0; k < kChains512; ++k) acc[k] = _mm512_set1_ps(start + 0.01f * k);
  const __m512 m = _mm512_set1_ps(kM), c = _mm512_set1_ps(kC);
  for (long s = 0; s < steps; ++s)
    for (auto& a : acc) a = _mm512_fmadd_ps(a, m, c);
  alignas(64) float lanes[kChains512][16];
  for (int k = 0; k < kChains512; ++k) _mm512_store_ps(lanes[k], acc[k]);
  float best = lanes[0][0];
  for (const auto& chain : lanes)
    for (float v : chain) best = v > best ? v : best;
  return best;
}

__attribute__((target("avx2,fma"))) float chains256(long steps, float start) {
  __m256 acc[kChains256];
  for (int k = 0; k < kChains256; ++k) acc[k] = _mm256_set1_ps(start + 0.01f * k);
  const __m256 m = _mm256_set1_ps(kM), c = _mm256_set1_ps(kC);
  for (long s = 0; s < steps; ++s)
    for (auto& a : acc) a = _mm256_fmadd_ps(a, m, c);
  alignas(32) float lanes[kChains256][8];
  for (int k = 0; k < kChains256; ++k) _mm256_store_ps(lanes[k], acc[k]);
  float best = lanes[0][0];
  for (const auto& chain : lanes)
    for (float v : chain) best = v > best ? v : best;
  return best;
}

}  // namespace

CpuPeak measure_cpu_fma_peak(int threads, double seconds) {
  CpuPeak peak;
  peak.threads = threads;
  float (*run)(long, float) = nullptr;
  int lanes = 0, chains = 0;
  if (__builtin_cpu_supports("avx512f")) {
    peak.isa = "avx512f", run = chains512, lanes = 16, chains = kChains512;
  } else if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    peak.isa = "avx2+fma", run = chains256, lanes = 8, chains = kChains256;
  } else {
    return peak;
  }
  // Calibrate the step count on one thread, then time all threads together.
  long steps = 1 << 16;
  for (;;) {
    auto t0 = std::chrono::steady_clock::now();
    run(steps, 1.0f);
    double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (dt > seconds / 8 || steps > (1L << 40)) {
      steps = static_cast<long>(static_cast<double>(steps) * seconds / std::max(dt, 1e-6));
      break;
    }
    steps *= 4;
  }
  std::vector<float> results(threads);
  std::vector<std::thread> pool;
  auto t0 = std::chrono::steady_clock::now();
  for (int t = 0; t < threads; ++t) pool.emplace_back([&, t] { results[t] = run(steps, 1.0f + 0.5f * t); });
  for (auto& th : pool) th.join();
  const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // Every chain has converged to 1 (0.999^steps of its start is left); a loop the
  // compiler had dropped would leave the start value.
  for (int t = 0; t < threads; ++t)
    if (!(std::fabs(results[t] - 1.0f) < 1e-4f))
      throw std::runtime_error("the CPU FMA peak loop computed " + std::to_string(results[t]) + " instead of 1");
  peak.gflops = 2.0 * lanes * chains * static_cast<double>(steps) * threads / dt * 1e-9;
  return peak;
}

}  // namespace vkdps::bench
