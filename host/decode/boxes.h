// Candidates to oriented 3D boxes in the runtime's one output convention (spec §5): LiDAR frame,
// (x, y, z) the geometric center, (l, w, h) with l along the heading, heading yaw counter-
// clockwise from +x (the OpenPCDet / nuScenes convention), wrapped to [−π, π).
#pragma once

#include <array>
#include <span>
#include <vector>

#include "host/decode/candidate.h"
#include "host/decode/decode_params.h"

namespace cn3d {

struct Box {
  int cls = 0;
  float score = 0.0f;
  float x = 0.0f, y = 0.0f, z = 0.0f;  // metres, geometric center
  float l = 0.0f, w = 0.0f, h = 0.0f;  // metres
  float yaw = 0.0f;                    // radians, [−π, π)
  // nuScenes models (paper only) also regress a BEV velocity (m/s); KITTI models leave it unset.
  bool has_velocity = false;
  std::array<float, 2> velocity{};
};

// Wraps an angle to [−π, π).
double wrap_angle(double radians);
// The same as a float, mapping a value that rounds up to float(π) to −float(π).
float wrap_angle_float(double radians);

// One candidate's box (spec §5):
//   x = (col + dx) · cell_x + x_min, y = (row + dy) · cell_y + y_min;
//   paper form: z center, (l, w, h) as regressed, yaw = atan2(sin, cos);
//   code form: z bottom (center = z + h/2), r = atan2(sin, cos) is KITTI's rotation_y and
//   yaw = −r − π/2 (with config.code_yaw_offset: yaw = −r, what the training code exports).
// Sizes are the raw regression (no clamp), as the training code reports them.
Box decode_box(const Candidate& candidate, const DecodeParams& config);
std::vector<Box> decode_boxes(std::span<const Candidate> candidates, const DecodeParams& config);

// The 4 bird's-eye corners of a box (x, y), counter-clockwise from front-left: center ± l/2
// along the heading, ± w/2 across it.
std::array<std::array<double, 2>, 4> bev_corners(const Box& box);

}  // namespace cn3d
