#include "tests/reference/voxelize.h"

#include <cmath>
#include <map>
#include <tuple>

namespace cn3d::ref {

Voxels voxelize(const PointCloud& cloud, const VoxelGridConfig& config) {
  const GridShape shape = grid_shape(config);
  const int64_t extent[3] = {shape.width, shape.height, shape.depth};
  Voxels out;
  std::map<std::tuple<int64_t, int64_t, int64_t>, size_t> voxel_of_cell;

  for (size_t i = 0; i < cloud.size(); ++i) {
    const auto p = cloud.point(i);
    bool in_range = true;
    for (int a = 0; a < 3; ++a)
      in_range = in_range && p[a] > config.point_range[a] && p[a] < config.point_range[a + 3];
    int64_t cell[3] = {0, 0, 0};
    for (int a = 0; a < 3 && in_range; ++a) {
      const float offset = p[a] - config.point_range[a];  // float32, as the training code
      cell[a] = static_cast<int64_t>(std::floor(offset / config.voxel_size[a]));
      in_range = cell[a] >= 0 && cell[a] < extent[a];
    }
    if (!in_range) {
      ++out.out_of_range;
      continue;
    }
    const auto key = std::make_tuple(cell[2], cell[1], cell[0]);
    auto found = voxel_of_cell.find(key);
    if (found == voxel_of_cell.end()) {
      if (out.coords.size() == static_cast<size_t>(config.max_voxels)) {
        out.dropped_at_voxel_cap = cloud.size() - i;  // the code stops reading here
        break;
      }
      found = voxel_of_cell.emplace(key, out.coords.size()).first;
      out.coords.push_back({0, static_cast<int32_t>(cell[2]), static_cast<int32_t>(cell[1]),
                            static_cast<int32_t>(cell[0])});
      out.point_indices.emplace_back();
    }
    auto& members = out.point_indices[found->second];
    if (members.size() == static_cast<size_t>(config.max_points_per_voxel)) {
      ++out.voxel_full;
      continue;
    }
    members.push_back(static_cast<int>(i));
  }

  for (const auto& members : out.point_indices) {
    std::vector<float> mean(static_cast<size_t>(cloud.num_features), 0.0f);
    for (int index : members)
      for (int f = 0; f < cloud.num_features; ++f) mean[f] += cloud.point(index)[f];
    for (float& value : mean) value /= static_cast<float>(members.size());
    out.mean_features.push_back(mean);
  }
  return out;
}

}  // namespace cn3d::ref
