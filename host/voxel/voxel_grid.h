// The voxel grid of a model: point range, voxel size and the hard-voxelization limits (spec §1).
#pragma once

#include <array>
#include <cstdint>

namespace cn3d {

struct VoxelGridConfig {
  // x_min, y_min, z_min, x_max, y_max, z_max in metres (LiDAR frame).
  std::array<float, 6> point_range{0.0f, -40.0f, -3.0f, 70.4f, 40.0f, 1.0f};
  std::array<float, 3> voxel_size{0.05f, 0.05f, 0.1f};  // x, y, z metres
  int max_points_per_voxel = 5;
  int max_voxels = 40000;
  int num_point_features = 4;

  // Throws std::invalid_argument naming the field when a value is out of range (non-finite,
  // non-positive voxel size, empty range, grid too large to index with int32 per axis, ...).
  void validate() const;
};

// Grid extent in voxels: W (x), H (y), D (z) = round((max - min) / size), as the training code.
struct GridShape {
  int64_t width = 0;   // x
  int64_t height = 0;  // y
  int64_t depth = 0;   // z
  int64_t cells() const { return width * height * depth; }
};
GridShape grid_shape(const VoxelGridConfig& config);

}  // namespace cn3d
