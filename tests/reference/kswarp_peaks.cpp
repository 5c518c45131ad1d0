#include "tests/reference/kswarp_peaks.h"

#include <algorithm>
#include <cmath>

namespace cn3d::ref {
namespace {

size_t at(const HostHead& head, int c, int row, int col) {
  return (static_cast<size_t>(c) * static_cast<size_t>(head.rows) + static_cast<size_t>(row)) *
             static_cast<size_t>(head.cols) +
         static_cast<size_t>(col);
}

// The paper's bilinear sample, literally: the 4 integer neighbours, outside the map counting 0.
double bilinear(const float* map, int rows, int cols, double u, double v) {
  if (std::isnan(u) || std::isnan(v)) return NAN;          // as the kernel: no sample
  if (std::abs(u) > 1e6 || std::abs(v) > 1e6) return 0.0;  // every neighbour far outside
  const long i0 = static_cast<long>(std::floor(u));
  const long j0 = static_cast<long>(std::floor(v));
  double sum = 0.0;
  for (long j = j0; j <= j0 + 1; ++j) {
    for (long i = i0; i <= i0 + 1; ++i) {
      if (i < 0 || i >= cols || j < 0 || j >= rows) continue;
      const double weight = std::max(0.0, 1.0 - std::abs(static_cast<double>(i) - u)) *
                            std::max(0.0, 1.0 - std::abs(static_cast<double>(j) - v));
      sum += static_cast<double>(map[j * cols + i]) * weight;
    }
  }
  return sum;
}

// The training code's corner read: truncate toward zero, clamp into the map, then
// grid_sample-nearest of the integer point, which is 0 on the last row and column.
float nearest(const float* map, int rows, int cols, float u, float v) {
  auto index = [](float p, int size) {
    if (std::isnan(p)) return 0L;
    const double t = std::trunc(std::clamp(static_cast<double>(p), -1.0, 1e9));
    return std::clamp(static_cast<long>(t), 0L, static_cast<long>(size - 1));
  };
  const long i = index(u, cols);
  const long j = index(v, rows);
  if (i == cols - 1 || j == rows - 1) return 0.0f;
  return map[j * cols + i];
}

}  // namespace

Keypoints keypoints(const HostHead& head, int row, int col, BoxConvention regression,
                    float inv_cell_x, float inv_cell_y) {
  const size_t p = at(head, 0, row, col);
  const float cx = static_cast<float>(col) + head.dx[p];
  const float cy = static_cast<float>(row) + head.dy[p];
  const float half_l = 0.5f * (head.length[p] * inv_cell_x);
  const float half_w = 0.5f * (head.width[p] * inv_cell_y);
  const float a = head.dir_cos[p], b = head.dir_sin[p];
  const float norm = std::sqrt(a * a + b * b);
  const float inv_norm = 1.0f / norm;
  float ct = norm > 0.0f ? a * inv_norm : 1.0f;
  float st = norm > 0.0f ? b * inv_norm : 0.0f;
  if (regression == BoxConvention::kCode) {  // θ = −r − π/2
    const float cos_r = ct;
    ct = -st;
    st = -cos_r;
  }
  const float ax = half_l * ct, ay = half_l * st;
  const float bx = -(half_w * st), by = half_w * ct;
  Keypoints k;
  k.u[0] = cx;
  k.v[0] = cy;
  k.u[1] = (cx + ax) + bx;
  k.v[1] = (cy + ay) + by;
  k.u[2] = (cx + ax) - bx;
  k.v[2] = (cy + ay) - by;
  k.u[3] = (cx - ax) - bx;
  k.v[3] = (cy - ay) - by;
  k.u[4] = (cx - ax) + bx;
  k.v[4] = (cy - ay) + by;
  return k;
}

std::vector<float> kswarp_confidence(const HostHead& head, KsWarpForm form,
                                     BoxConvention regression, float inv_cell_x, float inv_cell_y) {
  const int rows = head.rows, cols = head.cols;
  std::vector<float> confidence(static_cast<size_t>(head.num_classes) * rows * cols);
  for (int c = 0; c < head.num_classes; ++c) {
    const float* center = head.center.data() + at(head, c, 0, 0);
    const float* corner =
        form == KsWarpForm::kOff ? nullptr : head.corner.data() + at(head, c, 0, 0);
    for (int row = 0; row < rows; ++row) {
      for (int col = 0; col < cols; ++col) {
        float value = center[row * cols + col];
        if (form != KsWarpForm::kOff) {
          const Keypoints k = keypoints(head, row, col, regression, inv_cell_x, inv_cell_y);
          if (form == KsWarpForm::kPaper) {
            double sum = bilinear(center, rows, cols, k.u[0], k.v[0]);
            for (int i = 1; i < 5; ++i) sum += bilinear(corner, rows, cols, k.u[i], k.v[i]);
            value = static_cast<float>(sum / 5.0);
          } else {
            float corners = 0.0f;
            for (int i = 1; i < 5; ++i) corners += nearest(corner, rows, cols, k.u[i], k.v[i]);
            value = center[row * cols + col] + corners * 0.25f;
          }
        }
        confidence[at(head, c, row, col)] = value;
      }
    }
  }
  return confidence;
}

std::vector<Candidate> peaks(const std::vector<float>& confidence, const HostHead& head,
                             float threshold, int top_k) {
  std::vector<Candidate> found;
  for (int c = 0; c < head.num_classes; ++c) {
    for (int row = 0; row < head.rows; ++row) {
      for (int col = 0; col < head.cols; ++col) {
        const float value = confidence[at(head, c, row, col)];
        float pooled = -INFINITY;
        for (int r = std::max(row - 1, 0); r <= std::min(row + 1, head.rows - 1); ++r)
          for (int q = std::max(col - 1, 0); q <= std::min(col + 1, head.cols - 1); ++q)
            pooled = std::max(pooled, confidence[at(head, c, r, q)]);
        if (!(value == pooled && value > threshold)) continue;
        Candidate candidate;
        candidate.cls = c;
        candidate.row = row;
        candidate.col = col;
        candidate.score = value;
        const size_t p = at(head, 0, row, col);
        candidate.regression = {head.dx[p],    head.dy[p],     head.z[p],       head.length[p],
                                head.width[p], head.height[p], head.dir_cos[p], head.dir_sin[p]};
        found.push_back(candidate);
      }
    }
  }
  std::stable_sort(found.begin(), found.end(), [](const Candidate& a, const Candidate& b) {
    return a.score > b.score;  // stable: ties stay in (class, row, col) scan order
  });
  if (found.size() > static_cast<size_t>(top_k)) found.resize(static_cast<size_t>(top_k));
  return found;
}

}  // namespace cn3d::ref
