#include "host/ops/voxel_features.h"

#include <span>
#include <stdexcept>

#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

VoxelFeatureEncoder::VoxelFeatureEncoder(rt::Context& context, const VoxelGridConfig& config,
                                         rt::BufferArena& arena)
    : context_(context), arena_(arena), config_(config) {
  config_.validate();
  const size_t voxels = static_cast<size_t>(config_.max_voxels);
  const size_t features = static_cast<size_t>(config_.num_point_features);
  const size_t slots = static_cast<size_t>(config_.max_points_per_voxel);
  points_ = arena.plan<float>("voxel_points", voxels * slots * features);
  counts_ = arena.plan<int32_t>("voxel_counts", voxels);
  coords_ = arena.plan_output<int32_t>("voxel_coords", voxels * 4);  // for dumps
  features_ = arena.plan_output<float>("voxel_features", voxels * features);
  kernel_ = context.kernel("voxel_features.cl", "voxel_mean_features",
                           rt::BuildOptions()
                               .define("MAX_POINTS_PER_VOXEL", config_.max_points_per_voxel)
                               .define("NUM_POINT_FEATURES", config_.num_point_features));
}

void VoxelFeatureEncoder::run(const VoxelSet& voxels) {
  if (voxels.max_points_per_voxel != config_.max_points_per_voxel ||
      voxels.num_point_features != config_.num_point_features ||
      voxels.num_voxels > config_.max_voxels)
    throw std::invalid_argument("VoxelFeatureEncoder::run: voxel set does not match the config");
  num_voxels_ = voxels.num_voxels;
  const size_t n = static_cast<size_t>(num_voxels_);
  const size_t per_voxel =
      static_cast<size_t>(config_.max_points_per_voxel) * config_.num_point_features;
  auto points = arena_.get(points_);
  auto counts = arena_.get(counts_);
  auto coords = arena_.get(coords_);
  auto features = arena_.get(features_);
  auto& queue = context_.queue();
  points.write(queue, std::span(voxels.points).first(n * per_voxel));
  counts.write(queue, std::span(voxels.counts).first(n));
  coords.write(queue, std::span(voxels.coords).first(n * 4));
  if (n == 0) return;
  rt::check(kernel_.setArg(0, points.cl()), "clSetKernelArg(points)");
  rt::check(kernel_.setArg(1, counts.cl()), "clSetKernelArg(counts)");
  rt::check(kernel_.setArg(2, static_cast<cl_int>(num_voxels_)), "clSetKernelArg(num_voxels)");
  rt::check(kernel_.setArg(3, features.cl()), "clSetKernelArg(features)");
  context_.enqueue(kernel_, "voxel_mean_features", cl::NDRange(round_up(n, kLocalSize)),
                   cl::NDRange(kLocalSize));
}

}  // namespace cn3d
