// A peak of the confidence map (spec §5) with the box regression read at its pixel: what the
// fused KSWarp + peaks kernel writes, one fixed-size record per candidate, and what box decoding
// consumes.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace cn3d {

// Order of Candidate::regression: raw head outputs (after their activations) by meaning, whatever
// the head variant or channel order they came from (see HeadOutputs in host/ops/kswarp_peaks.h).
enum RegressionIndex : int {
  kRegDx = 0,      // sub-pixel offset along col (x)
  kRegDy = 1,      // sub-pixel offset along row (y)
  kRegZ = 2,       // z, metres (box center for paper-form models, bottom face for code-form)
  kRegLength = 3,  // metres, along the heading
  kRegWidth = 4,   // metres, across the heading
  kRegHeight = 5,  // metres
  kRegCos = 6,     // cosine-like direction component (cos θ paper-form, cos r code-form)
  kRegSin = 7,     // sine-like direction component
  kRegCount = 8,
};

struct Candidate {
  int32_t cls = 0;
  int32_t row = 0;  // output-map pixel
  int32_t col = 0;
  float score = 0.0f;  // KSWarp confidence
  std::array<float, kRegCount> regression{};
};
static_assert(sizeof(Candidate) == 48, "the device writes 12 words per candidate");

// The deterministic order of detections: score descending, then class, row, col ascending.
inline bool candidate_before(const Candidate& a, const Candidate& b) {
  if (a.score != b.score) return a.score > b.score;
  if (a.cls != b.cls) return a.cls < b.cls;
  if (a.row != b.row) return a.row < b.row;
  return a.col < b.col;
}

// Keeps the k first candidates in candidate_before order, sorted (all of them if fewer).
void keep_top_k(std::vector<Candidate>& candidates, int k);

}  // namespace cn3d
