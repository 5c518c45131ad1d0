#include "host/voxel/voxel_grid.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace cn3d {
namespace {

// Per-axis limit: coordinates are int32 and the BEV maps (W/4 x H/4 x C floats) must be
// allocatable; 2^17 voxels per axis is over 6 km at 5 cm.
constexpr int64_t kMaxVoxelsPerAxis = int64_t{1} << 17;
constexpr int64_t kMaxGridCells = int64_t{1} << 40;
constexpr int kMaxPointsPerVoxelLimit = 1024;
constexpr int kMaxVoxelsLimit = 4'000'000;

[[noreturn]] void invalid(const std::string& field, const std::string& why) {
  throw std::invalid_argument("voxel config: " + field + " " + why);
}

}  // namespace

void VoxelGridConfig::validate() const {
  static const char* axis[] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    const float lo = point_range[a], hi = point_range[a + 3], size = voxel_size[a];
    if (!std::isfinite(lo) || !std::isfinite(hi))
      invalid(std::string("point_range.") + axis[a], "must be finite");
    if (!(hi > lo)) invalid(std::string("point_range.") + axis[a], "max must exceed min");
    if (!std::isfinite(size) || !(size > 0.0f))
      invalid(std::string("voxel_size.") + axis[a], "must be a positive number");
    const double cells = std::round((static_cast<double>(hi) - lo) / size);
    if (cells < 1.0 || cells > static_cast<double>(kMaxVoxelsPerAxis))
      invalid(std::string("voxel_size.") + axis[a],
              "gives " + std::to_string(cells) + " voxels along the axis (1 to " +
                  std::to_string(kMaxVoxelsPerAxis) + " allowed)");
  }
  const GridShape shape = grid_shape(*this);
  if (shape.cells() > kMaxGridCells)
    invalid("voxel_size", "gives a grid of " + std::to_string(shape.cells()) + " cells (limit " +
                              std::to_string(kMaxGridCells) + ")");
  if (max_points_per_voxel < 1 || max_points_per_voxel > kMaxPointsPerVoxelLimit)
    invalid("max_points_per_voxel", "must be in 1.." + std::to_string(kMaxPointsPerVoxelLimit));
  if (max_voxels < 1 || max_voxels > kMaxVoxelsLimit)
    invalid("max_voxels", "must be in 1.." + std::to_string(kMaxVoxelsLimit));
  if (num_point_features < 3 || num_point_features > 16)
    invalid("num_point_features", "must be in 3..16");
}

GridShape grid_shape(const VoxelGridConfig& config) {
  const auto cells = [&](int a) {
    return static_cast<int64_t>(
        std::llround((static_cast<double>(config.point_range[a + 3]) - config.point_range[a]) /
                     config.voxel_size[a]));
  };
  return GridShape{cells(0), cells(1), cells(2)};
}

}  // namespace cn3d
