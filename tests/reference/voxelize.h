// Plain reference of hard voxelization and the mean voxel feature (spec §1), written for
// obviousness, not speed: a std::map from (z, y, x) to voxel number, one pass in file order.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "host/io/point_cloud.h"
#include "host/voxel/voxel_grid.h"

namespace cn3d::ref {

struct Voxels {
  std::vector<std::array<int32_t, 4>> coords;     // (batch, z, y, x) per voxel, in voxel order
  std::vector<std::vector<int>> point_indices;    // the kept points of each voxel, file order
  std::vector<std::vector<float>> mean_features;  // per voxel, num_point_features values
  size_t out_of_range = 0;
  size_t voxel_full = 0;
  size_t dropped_at_voxel_cap = 0;
};

Voxels voxelize(const PointCloud& cloud, const VoxelGridConfig& config);

}  // namespace cn3d::ref
