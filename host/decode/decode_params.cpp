#include "host/decode/decode_params.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace cn3d {

void DecodeParams::validate() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("DecodeParams: " + what); };
  if (!std::isfinite(score_threshold) || score_threshold < 0.0f)
    fail("score_threshold must be finite and >= 0");
  if (top_k < 1) fail("top_k must be >= 1");
  if (!std::isfinite(x_min) || !std::isfinite(y_min)) fail("x_min and y_min must be finite");
  if (!std::isfinite(cell_x) || !(cell_x > 0.0f)) fail("cell_x must be finite and > 0");
  if (!std::isfinite(cell_y) || !(cell_y > 0.0f)) fail("cell_y must be finite and > 0");
}

DecodeParams decode_params_for_grid(const VoxelGridConfig& grid, int output_stride) {
  if (output_stride < 1) throw std::invalid_argument("decode_params_for_grid: stride must be >= 1");
  DecodeParams params;
  params.x_min = grid.point_range[0];
  params.y_min = grid.point_range[1];
  params.cell_x = static_cast<float>(output_stride) * grid.voxel_size[0];
  params.cell_y = static_cast<float>(output_stride) * grid.voxel_size[1];
  params.validate();
  return params;
}

DecodeParams decode_params(const ModelConfig& model) {
  DecodeParams params = decode_params_for_grid(model.voxel, DecodeConfig::kOutputStride);
  params.kswarp = model.decode.kswarp;
  params.box_convention = model.decode.box_convention;
  params.score_threshold = model.decode.score_threshold;
  params.top_k = model.decode.top_k;
  params.code_yaw_offset = model.decode.code_yaw_offset;
  params.validate();
  return params;
}

}  // namespace cn3d
