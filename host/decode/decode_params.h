// What the decoding stage needs to know (spec §5): the model config's decode section (KSWarp
// form, box convention, threshold, K, the yaw-offset switch; host/model/model_config.h) plus the
// bird's-eye geometry of the head's output map. decode_params(model) fills it; the command line
// may override score_threshold and top_k.
#pragma once

#include "host/model/model_config.h"
#include "host/voxel/voxel_grid.h"

namespace cn3d {

// KsWarpForm (kPaper: mean of 5 bilinear samples, range [0, 1]; kCode: center heatmap at the
// pixel + mean of 4 nearest corner reads, corners truncated and clamped, last row/column 0,
// range [0, 2]; kOff: the center heatmap) and BoxConvention (kPaper: dims (l, w, h), z center,
// (cos θ, sin θ); kCode: mmdetection3d 0.8, dims (w, l, h), z bottom, (sin r, cos r) of KITTI's
// rotation_y r, θ = −r − π/2) come from the model config.
struct DecodeParams {
  KsWarpForm kswarp = KsWarpForm::kPaper;
  BoxConvention box_convention = BoxConvention::kPaper;
  float score_threshold = 0.1f;  // a peak must have confidence > score_threshold
  int top_k = 50;                // peaks kept over all classes

  // Bird's-eye geometry of the output map: pixel (row, col) covers
  // x ∈ x_min + [col, col + 1) · cell_x, y ∈ y_min + [row, row + 1) · cell_y (metres).
  float x_min = 0.0f;
  float y_min = -40.0f;
  float cell_x = 0.2f;  // output stride R times the voxel size along x
  float cell_y = 0.2f;

  // Code convention only: report the heading the training code's KITTI export writes
  // (rotation_y = r − π/2, i.e. θ = −r), 90° away from its own training target. Default off:
  // the consistent θ = −r − π/2.
  bool code_yaw_offset = false;

  // Throws std::invalid_argument naming the field (non-finite, non-positive cell, top_k < 1,
  // negative threshold).
  void validate() const;
};

// The geometry of a model's output map from its voxel grid and output stride (R = 4 for
// CenterNet3D): x_min, y_min from the point range, cell = stride · voxel size; the decode
// fields keep their defaults.
DecodeParams decode_params_for_grid(const VoxelGridConfig& grid, int output_stride);

// Everything from a model config: its decode section and its grid's geometry.
DecodeParams decode_params(const ModelConfig& model);

}  // namespace cn3d
