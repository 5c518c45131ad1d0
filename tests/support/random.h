// Seeded random test data shared by the conv tests and benchmarks.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "host/ops/batch_norm.h"

namespace cn3d::test {

inline std::vector<float> random_vector(size_t n, std::mt19937& rng, float lo = -1.0f,
                                        float hi = 1.0f) {
  std::uniform_real_distribution<float> dist(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(rng);
  return v;
}

// The same from a fresh generator seeded with `seed`.
inline std::vector<float> random_vector(size_t n, uint32_t seed, float lo, float hi) {
  std::mt19937 rng(seed);
  return random_vector(n, rng, lo, hi);
}

// A BatchNorm with non-trivial statistics (scale and shift far from 1 and 0).
inline BatchNorm random_batch_norm(int channels, std::mt19937& rng) {
  const auto n = static_cast<size_t>(channels);
  return BatchNorm{random_vector(n, rng, 0.5f, 1.5f), random_vector(n, rng, -0.5f, 0.5f),
                   random_vector(n, rng, -0.3f, 0.3f), random_vector(n, rng, 0.2f, 2.0f), 1e-3f};
}

}  // namespace cn3d::test
