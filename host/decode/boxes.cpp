#include "host/decode/boxes.h"

#include <cmath>
#include <numbers>

namespace cn3d {

double wrap_angle(double radians) {
  constexpr double kPi = std::numbers::pi;
  double wrapped = std::fmod(radians + kPi, 2.0 * kPi);
  if (wrapped < 0.0) wrapped += 2.0 * kPi;
  wrapped -= kPi;
  // fmod can land exactly on the upper end through rounding.
  return wrapped >= kPi ? wrapped - 2.0 * kPi : wrapped;
}

float wrap_angle_float(double radians) {
  const auto pi = static_cast<float>(std::numbers::pi);
  const auto wrapped = static_cast<float>(wrap_angle(radians));
  return wrapped >= pi ? -pi : wrapped;
}

Box decode_box(const Candidate& candidate, const DecodeParams& config) {
  const auto& reg = candidate.regression;
  Box box;
  box.cls = candidate.cls;
  box.score = candidate.score;
  box.x = static_cast<float>((static_cast<double>(candidate.col) + reg[kRegDx]) * config.cell_x +
                             config.x_min);
  box.y = static_cast<float>((static_cast<double>(candidate.row) + reg[kRegDy]) * config.cell_y +
                             config.y_min);
  box.l = reg[kRegLength];
  box.w = reg[kRegWidth];
  box.h = reg[kRegHeight];
  const double angle = std::atan2(static_cast<double>(reg[kRegSin]), reg[kRegCos]);
  constexpr double kHalfPi = std::numbers::pi / 2.0;
  if (config.box_convention == BoxConvention::kPaper) {
    box.z = reg[kRegZ];
    box.yaw = wrap_angle_float(angle);
  } else {
    box.z = static_cast<float>(static_cast<double>(reg[kRegZ]) + 0.5 * reg[kRegHeight]);
    box.yaw = wrap_angle_float(config.code_yaw_offset ? -angle : -angle - kHalfPi);
  }
  return box;
}

std::vector<Box> decode_boxes(std::span<const Candidate> candidates, const DecodeParams& config) {
  std::vector<Box> boxes;
  boxes.reserve(candidates.size());
  for (const Candidate& candidate : candidates) boxes.push_back(decode_box(candidate, config));
  return boxes;
}

std::array<std::array<double, 2>, 4> bev_corners(const Box& box) {
  const double c = std::cos(static_cast<double>(box.yaw));
  const double s = std::sin(static_cast<double>(box.yaw));
  const double hl = 0.5 * box.l, hw = 0.5 * box.w;
  const double ax = hl * c, ay = hl * s;   // half length along the heading
  const double bx = -hw * s, by = hw * c;  // half width across it (to the left)
  return {{{box.x + ax + bx, box.y + ay + by},
           {box.x - ax + bx, box.y - ay + by},
           {box.x - ax - bx, box.y - ay - by},
           {box.x + ax - bx, box.y + ay - by}}};
}

}  // namespace cn3d
