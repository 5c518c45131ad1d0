#include "bench/support/fma_peak.h"

#include <immintrin.h>
#include <omp.h>

#include <algorithm>
#include <chrono>

// Built with -march=native (bench/CMakeLists.txt), like the SGEMM ceiling: the peak of this
// machine, not of a baseline x86-64.
namespace cn3d::bench {
namespace {

// Enough independent accumulator chains to cover the FMA latency (4 cycles) times two FMA ports,
// few enough to stay in registers (16 ymm with AVX2; 32 zmm with AVX-512).
#if defined(__AVX512F__)
using Vec = __m512;
constexpr int kLanes = 16, kChains = 12;
inline Vec splat(float v) { return _mm512_set1_ps(v); }
inline Vec fma(Vec a, Vec b, Vec c) { return _mm512_fmadd_ps(a, b, c); }
inline float first(Vec v) { return _mm512_cvtss_f32(v); }
#elif defined(__FMA__)
using Vec = __m256;
constexpr int kLanes = 8, kChains = 10;
inline Vec splat(float v) { return _mm256_set1_ps(v); }
inline Vec fma(Vec a, Vec b, Vec c) { return _mm256_fmadd_ps(a, b, c); }
inline float first(Vec v) { return _mm256_cvtss_f32(v); }
#else
using Vec = float;  // no FMA: a scalar multiply-add loop, reported as such by fma_peak_lanes()
constexpr int kLanes = 1, kChains = 8;
inline Vec splat(float v) { return v; }
inline Vec fma(Vec a, Vec b, Vec c) { return a * b + c; }
inline float first(Vec v) { return v; }
#endif

constexpr long kIterations = 20'000'000;

// One thread's loop; returns a value that depends on every chain so nothing is dropped.
float fma_loop(float seed) {
  Vec acc[kChains];
  for (int i = 0; i < kChains; ++i) acc[i] = splat(seed + 0.001f * static_cast<float>(i));
  const Vec mul = splat(0.9999999f), add = splat(1e-7f);
  for (long it = 0; it < kIterations; ++it)
    for (int i = 0; i < kChains; ++i) acc[i] = fma(acc[i], mul, add);
  float sum = 0.0f;
  for (int i = 0; i < kChains; ++i) sum += first(acc[i]);
  return sum;
}

}  // namespace

int fma_peak_lanes() { return kLanes; }

double fma_peak_gflops(int threads) {
  threads = std::max(threads, 1);
  double best = 1e30;
  volatile float sink = 0.0f;
  for (int rep = 0; rep < 3; ++rep) {
    const auto start = std::chrono::steady_clock::now();
    float total = 0.0f;
#pragma omp parallel for num_threads(threads) reduction(+ : total) schedule(static, 1)
    for (int t = 0; t < threads; ++t) total += fma_loop(1.0f + static_cast<float>(t));
    const auto stop = std::chrono::steady_clock::now();
    sink = sink + total;
    best = std::min(best, std::chrono::duration<double>(stop - start).count());
  }
  const double flops = 2.0 * kLanes * kChains * static_cast<double>(kIterations) * threads;
  return flops / best * 1e-9;
}

}  // namespace cn3d::bench
