// Plain host reference of KSWarp, the 3x3 max-pool peak rule and top-K (spec §5), straight from
// the formulas, for tests/kswarp_peaks_test.cpp.
#pragma once

#include <vector>

#include "host/decode/candidate.h"
#include "host/decode/decode_params.h"

namespace cn3d::ref {

// A head's outputs on the host, planar, by meaning (what HeadOutputs points at on the device).
struct HostHead {
  int num_classes = 1;
  int rows = 0;
  int cols = 0;
  std::vector<float> center, corner;                                      // [C][rows][cols]
  std::vector<float> dx, dy, z, length, width, height, dir_cos, dir_sin;  // [rows][cols]
};

// The 5 keypoints (center, then the 4 BEV corners) of the box regressed at pixel (row, col), in
// pixel coordinates (col, row): center (col + dx, row + dy), corners ± l/2 along the heading,
// ± w/2 across it; sizes in pixels = metres · inv_cell; heading from the normalized direction
// pair (θ itself for paper-form regressions, θ = −r − π/2 for code-form). Float arithmetic in
// the kernel's order, so the code form's truncation sees the same points.
struct Keypoints {
  float u[5];
  float v[5];
};
Keypoints keypoints(const HostHead& head, int row, int col, BoxConvention regression,
                    float inv_cell_x, float inv_cell_y);

// The confidence map [C][rows][cols]:
//   paper: (1/5) Σ over the 5 keypoints of Σ_{i,j} χ_ij · max(0, 1 − |i − u|) · max(0, 1 − |j − v|)
//          (i ∈ {⌊u⌋, ⌊u⌋ + 1}, j ∈ {⌊v⌋, ⌊v⌋ + 1}, outside the map χ = 0; evaluated in double);
//   code:  center[c][row][col] + (1/4) Σ over the corners of the nearest read at the truncated,
//          clamped corner, 0 on the last row and column;
//   off:   center[c][row][col].
std::vector<float> kswarp_confidence(const HostHead& head, KsWarpForm form,
                                     BoxConvention regression, float inv_cell_x, float inv_cell_y);

// Every pixel whose confidence equals the maximum of its 3x3 neighbourhood within the map and
// exceeds the threshold, with the head's regression at the pixel, sorted by score descending,
// then class, row, col ascending, and cut to top_k.
std::vector<Candidate> peaks(const std::vector<float>& confidence, const HostHead& head,
                             float threshold, int top_k);

}  // namespace cn3d::ref
