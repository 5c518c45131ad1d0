// SplitMix64: tiny, well mixed and defined bit for bit, so seeded data (synthetic scenes,
// random-weight models) is identical on every machine and standard library
// (std::uniform_real_distribution and std::normal_distribution are not portable).
#pragma once

#include <cstdint>
#include <string_view>

namespace cn3d {

class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}

  uint64_t next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1) with 53 random bits.
  double unit() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  // Uniform in [lo, hi), computed in double and rounded once (only + and *: bit-exact).
  float uniform(float lo, float hi) {
    const double u = unit();
    return static_cast<float>(lo + (hi - lo) * u);
  }

 private:
  uint64_t state_;
};

// FNV-1a of a string: a stable per-name seed component (e.g. one stream per tensor name).
inline uint64_t fnv1a64(std::string_view text) {
  uint64_t hash = 0xCBF29CE484222325ull;
  for (const char c : text) {
    hash ^= static_cast<unsigned char>(c);
    hash *= 0x100000001B3ull;
  }
  return hash;
}

}  // namespace cn3d
