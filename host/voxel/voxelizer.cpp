#include "host/voxel/voxelizer.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>

namespace cn3d {
namespace {

uint64_t hash_key(int64_t key) {
  // Fibonacci hashing; the caller masks the result (top bits are mixed down first).
  const uint64_t h = static_cast<uint64_t>(key) * 0x9E3779B97F4A7C15ull;
  return h ^ (h >> 29);
}

}  // namespace

Voxelizer::Voxelizer(const VoxelGridConfig& config) : config_(config) {
  config_.validate();
  shape_ = grid_shape(config_);
  // Load factor <= 1/2 at the voxel cap keeps probe chains short.
  const uint64_t capacity = std::bit_ceil(static_cast<uint64_t>(config_.max_voxels) * 2);
  table_.assign(capacity, Slot{0, 0, 0});
  mask_ = capacity - 1;
}

int32_t* Voxelizer::find_or_null(int64_t key) {
  for (uint64_t i = hash_key(key) & mask_;; i = (i + 1) & mask_) {
    Slot& slot = table_[i];
    if (slot.generation != generation_) return nullptr;
    if (slot.key == key) return &slot.voxel;
  }
}

int32_t* Voxelizer::insert(int64_t key, int32_t voxel) {
  for (uint64_t i = hash_key(key) & mask_;; i = (i + 1) & mask_) {
    Slot& slot = table_[i];
    if (slot.generation != generation_) {
      slot = Slot{key, voxel, generation_};
      return &slot.voxel;
    }
  }
}

void Voxelizer::voxelize(PointCloudView cloud, VoxelSet& out) {
  const int features = config_.num_point_features;
  if (cloud.num_features != features)
    throw std::invalid_argument("voxelize: cloud has " + std::to_string(cloud.num_features) +
                                " features per point, the config expects " +
                                std::to_string(features));
  const int slots = config_.max_points_per_voxel;
  const size_t max_voxels = static_cast<size_t>(config_.max_voxels);
  if (out.counts.size() != max_voxels || out.max_points_per_voxel != slots ||
      out.num_point_features != features) {
    out.points.assign(max_voxels * slots * features, 0.0f);
    out.counts.assign(max_voxels, 0);
    out.coords.assign(max_voxels * 4, 0);
    out.max_points_per_voxel = slots;
    out.num_point_features = features;
  } else {
    // Only the previous frame's voxels hold data; clear just those.
    std::fill_n(out.points.begin(), static_cast<size_t>(out.num_voxels) * slots * features, 0.0f);
  }
  if (++generation_ == 0) {  // wrapped: stamps from 2^32 frames ago could alias
    std::fill(table_.begin(), table_.end(), Slot{0, 0, 0});
    generation_ = 1;
  }

  VoxelizationStats stats;
  stats.points_in = cloud.size();
  int32_t num_voxels = 0;
  const float* lo = config_.point_range.data();
  const float* hi = config_.point_range.data() + 3;
  const float* size = config_.voxel_size.data();
  const int64_t extent[3] = {shape_.width, shape_.height, shape_.depth};

  for (size_t i = 0; i < cloud.size(); ++i) {
    const float* p = cloud.values.data() + i * features;
    // Strictly inside the range on every axis (NaN fails every comparison).
    if (!(p[0] > lo[0] && p[0] < hi[0] && p[1] > lo[1] && p[1] < hi[1] && p[2] > lo[2] &&
          p[2] < hi[2])) {
      ++stats.out_of_range;
      continue;
    }
    // float32 arithmetic, as the training code's voxelization kernel.
    int64_t cell[3];
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      cell[a] = static_cast<int64_t>(std::floor((p[a] - lo[a]) / size[a]));
      inside = inside && cell[a] >= 0 && cell[a] < extent[a];
    }
    if (!inside) {
      ++stats.out_of_range;
      continue;
    }
    const int64_t key = (cell[2] * shape_.height + cell[1]) * shape_.width + cell[0];
    int32_t* voxel = find_or_null(key);
    if (voxel == nullptr) {
      if (static_cast<size_t>(num_voxels) == max_voxels) {
        stats.dropped_at_voxel_cap = cloud.size() - i;
        break;
      }
      voxel = insert(key, num_voxels);
      int32_t* coord = out.coords.data() + static_cast<size_t>(num_voxels) * 4;
      coord[0] = 0;
      coord[1] = static_cast<int32_t>(cell[2]);
      coord[2] = static_cast<int32_t>(cell[1]);
      coord[3] = static_cast<int32_t>(cell[0]);
      out.counts[num_voxels] = 0;
      ++num_voxels;
    }
    int32_t& count = out.counts[*voxel];
    if (count == slots) {
      ++stats.voxel_full;
      continue;
    }
    std::copy_n(p, features,
                out.points.data() + (static_cast<size_t>(*voxel) * slots + count) * features);
    ++count;
    ++stats.points_kept;
  }
  out.num_voxels = num_voxels;
  out.stats = stats;
}

}  // namespace cn3d
