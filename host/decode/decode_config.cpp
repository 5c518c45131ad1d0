#include "host/decode/decode_config.h"

#include <cmath>
#include <stdexcept>

namespace cn3d {

const char* to_string(KSWarpForm form) {
  switch (form) {
    case KSWarpForm::paper:
      return "paper";
    case KSWarpForm::code:
      return "code";
    case KSWarpForm::off:
      return "off";
  }
  return "?";
}

const char* to_string(RegressionForm form) {
  return form == RegressionForm::paper ? "paper" : "code";
}

KSWarpForm parse_kswarp_form(const std::string& text) {
  if (text == "paper") return KSWarpForm::paper;
  if (text == "code") return KSWarpForm::code;
  if (text == "off") return KSWarpForm::off;
  throw std::invalid_argument("unknown KSWarp form '" + text + "' (expected paper, code or off)");
}

RegressionForm parse_regression_form(const std::string& text) {
  if (text == "paper") return RegressionForm::paper;
  if (text == "code") return RegressionForm::code;
  throw std::invalid_argument("unknown regression form '" + text + "' (expected paper or code)");
}

void DecodeConfig::validate() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("DecodeConfig: " + what); };
  if (!std::isfinite(threshold) || threshold < 0.0f) fail("threshold must be finite and >= 0");
  if (top_k < 1) fail("top_k must be >= 1");
  if (!std::isfinite(x_min) || !std::isfinite(y_min)) fail("x_min and y_min must be finite");
  if (!std::isfinite(cell_x) || !(cell_x > 0.0f)) fail("cell_x must be finite and > 0");
  if (!std::isfinite(cell_y) || !(cell_y > 0.0f)) fail("cell_y must be finite and > 0");
}

DecodeConfig decode_config_for_grid(const VoxelGridConfig& grid, int output_stride) {
  if (output_stride < 1) throw std::invalid_argument("decode_config_for_grid: stride must be >= 1");
  DecodeConfig config;
  config.x_min = grid.point_range[0];
  config.y_min = grid.point_range[1];
  config.cell_x = static_cast<float>(output_stride) * grid.voxel_size[0];
  config.cell_y = static_cast<float>(output_stride) * grid.voxel_size[1];
  config.validate();
  return config;
}

}  // namespace cn3d
