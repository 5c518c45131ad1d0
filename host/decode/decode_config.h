// What the decoding stage of a model needs to know (spec §5): which KSWarp form scores the
// pixels, which convention the box regression was trained in, the peak threshold and count, and
// the bird's-eye geometry of the head's output map. Plain data: the model config fills it, the
// command line may override threshold and top_k.
#pragma once

#include <string>

#include "host/voxel/voxel_grid.h"

namespace cn3d {

// How the confidence of a pixel is computed from the heatmaps (spec §5).
enum class KSWarpForm {
  paper,  // mean of 5 bilinear samples: the box center in the center heatmap, its 4 BEV corners
          // in the corner heatmap (range [0, 1])
  code,   // the training code: center heatmap at the pixel + mean of 4 nearest corner reads,
          // corners truncated toward zero and clamped, last row/column reading 0 (range [0, 2])
  off,    // no KSWarp (ablation): the center heatmap
};

// The convention the box regression was trained in (spec §4, §5).
enum class RegressionForm {
  paper,  // dims (l, w, h), z of the box center, direction (cos θ, sin θ) of the heading itself
  code,   // mmdetection3d 0.8: dims (w, l, h), z of the bottom face, direction (sin r, cos r) of
          // KITTI's rotation_y r; heading θ = −r − π/2
};

const char* to_string(KSWarpForm form);
const char* to_string(RegressionForm form);
// "paper", "code", "off" / "paper", "code"; anything else: std::invalid_argument naming it.
KSWarpForm parse_kswarp_form(const std::string& text);
RegressionForm parse_regression_form(const std::string& text);

struct DecodeConfig {
  KSWarpForm kswarp = KSWarpForm::paper;
  RegressionForm regression = RegressionForm::paper;
  float threshold = 0.1f;  // a peak must have confidence > threshold
  int top_k = 50;          // peaks kept over all classes

  // Bird's-eye geometry of the output map: pixel (row, col) covers
  // x ∈ x_min + [col, col + 1) · cell_x, y ∈ y_min + [row, row + 1) · cell_y (metres).
  float x_min = 0.0f;
  float y_min = -40.0f;
  float cell_x = 0.2f;  // output stride R times the voxel size along x
  float cell_y = 0.2f;

  // Code-form models only: report the heading the training code's KITTI export writes
  // (rotation_y = r − π/2, i.e. θ = −r), 90° away from its own training target. Default off:
  // the consistent θ = −r − π/2.
  bool code_yaw_defect = false;

  // Throws std::invalid_argument naming the field (non-finite, non-positive cell, top_k < 1,
  // negative threshold).
  void validate() const;
};

// The geometry of a model's output map from its voxel grid and output stride (R = 4 for
// CenterNet3D): x_min, y_min from the point range, cell = stride · voxel size.
DecodeConfig decode_config_for_grid(const VoxelGridConfig& grid, int output_stride);

}  // namespace cn3d
