// Voxel feature encoding on the device: the mean of each voxel's kept points (spec §1).
#pragma once

#include <cstdint>

#include "host/voxel/voxel_grid.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"

namespace cn3d {

class VoxelFeatureEncoder {
 public:
  // Plans its buffers in `arena` for the config's max_voxels; the arena owner allocates.
  VoxelFeatureEncoder(rt::Context& context, const VoxelGridConfig& config, rt::BufferArena& arena);

  // Uploads the voxels (points, counts, coords) and enqueues the mean kernel. Returns
  // immediately; results are ready once the queue has finished.
  void run(const VoxelSet& voxels);

  int num_voxels() const { return num_voxels_; }
  // [max_voxels][num_point_features] float; the first num_voxels() rows are valid.
  rt::Buffer<float> features() const { return arena_.get(features_); }
  // [max_voxels][4] int32 (batch, z, y, x); the first num_voxels() rows are valid.
  rt::Buffer<int32_t> coords() const { return arena_.get(coords_); }

  // Work-group size of the launch: fixed, so PoCL compiles the kernel once for every frame.
  static constexpr size_t kLocalSize = 64;

 private:
  rt::Context& context_;
  rt::BufferArena& arena_;
  VoxelGridConfig config_;
  cl::Kernel kernel_;
  rt::BufferId<float> points_;
  rt::BufferId<int32_t> counts_;
  rt::BufferId<int32_t> coords_;
  rt::BufferId<float> features_;
  int num_voxels_ = 0;
};

}  // namespace cn3d
