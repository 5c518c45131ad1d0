// Hard voxelization on the host (spec §1): which points go into which voxel, in the training
// code's order. The assignment is sequential by definition (voxels are numbered by their first
// point; the cap stops reading at the first point that needs one voxel too many), so it runs
// here; the feature mean runs on the device (ops/voxel_features). docs/architecture.md has the
// measurements behind the split.
#pragma once

#include <cstdint>
#include <vector>

#include "host/io/point_cloud.h"
#include "host/voxel/voxel_grid.h"

namespace cn3d {

struct VoxelizationStats {
  size_t points_in = 0;             // points offered (after the reader's non-finite filter)
  size_t points_kept = 0;           // points that went into a voxel slot
  size_t out_of_range = 0;          // outside the point range or the grid
  size_t voxel_full = 0;            // fell into a voxel that already had max_points_per_voxel
  size_t dropped_at_voxel_cap = 0;  // the point that needed voxel max_voxels + 1, and all after it
};

// The training code's (voxels, num_points, coors) triple, sized for the config's caps.
struct VoxelSet {
  int num_voxels = 0;
  int max_points_per_voxel = 0;
  int num_point_features = 0;
  // [max_voxels][max_points_per_voxel][num_point_features]; slots past a voxel's count are 0.
  std::vector<float> points;
  std::vector<int32_t> counts;  // [max_voxels] kept points per voxel, 1..max_points_per_voxel
  std::vector<int32_t> coords;  // [max_voxels][4] (batch, z, y, x)
  VoxelizationStats stats;
};

// Reusable: the hash table and the output buffers are sized once for the config, so voxelizing
// a frame allocates nothing.
class Voxelizer {
 public:
  explicit Voxelizer(const VoxelGridConfig& config);

  const VoxelGridConfig& config() const { return config_; }
  const GridShape& shape() const { return shape_; }

  // Fills `out` (resized on first use). Points must have config.num_point_features values.
  void voxelize(PointCloudView cloud, VoxelSet& out);

 private:
  // Open addressing with linear probing over linear voxel keys; a generation stamp per slot
  // makes clearing between frames free.
  struct Slot {
    int64_t key;
    int32_t voxel;
    uint32_t generation;
  };
  int32_t* find_or_null(int64_t key);
  int32_t* insert(int64_t key, int32_t voxel);

  VoxelGridConfig config_;
  GridShape shape_;
  std::vector<Slot> table_;
  uint64_t mask_ = 0;
  uint32_t generation_ = 0;
};

}  // namespace cn3d
