// The sparse 3D encoder of spec §2 on the device: from the voxel features (ops/voxel_features)
// to the BEV map in the CHW8 layout (ops/feature_map.h), channel c*D + d of the last stage.
//
// Per frame: the rulebooks of every key are built on the host from the voxel coordinates
// (host/sparse/rulebook), uploaded, then every layer is enqueued (ops/sparse_conv) and the last
// stage densified (kernels/sparse_to_bev.cl). All device buffers are planned in the caller's
// BufferArena at construction, sized for the site capacity of each stage (see site_capacity):
// a frame whose sites exceed a capacity is refused with std::runtime_error before anything is
// written to the device.
#pragma once

#include <array>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "host/ops/batch_norm.h"
#include "host/ops/feature_map.h"
#include "host/ops/sparse_conv.h"
#include "host/sparse/rulebook.h"
#include "host/voxel/voxel_grid.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"

namespace cn3d {

struct SparseLayerSpec {
  std::string name;       // checkpoint prefix of the conv ("middle_encoder.conv0.0")
  std::string bn_prefix;  // checkpoint prefix of its BatchNorm ("middle_encoder.conv0.1")
  bool submanifold = true;
  int in_channels = 0;
  int out_channels = 0;
  std::array<int, 3> kernel{3, 3, 3};  // (d, h, w)
  std::array<int, 3> stride{1, 1, 1};
  std::array<int, 3> padding{1, 1, 1};
  std::string rulebook;       // key; layers with the same key share one rulebook
  float leaky_slope = 0.01f;  // LeakyReLU after the BatchNorm

  sparse::ConvGeometry geometry() const { return {kernel, stride, padding}; }
};

// The 14 layers of spec §2 (KITTI Car), with their checkpoint prefixes and rulebook keys.
std::vector<SparseLayerSpec> kitti_sparse_encoder_layers();

// Weights of one layer: the checkpoint's conv weight [kD][kH][kW][Cin][Cout] and its BatchNorm.
struct SparseLayerWeights {
  std::vector<float> weight;
  BatchNorm bn;
};

// Seeded random weights and BatchNorm statistics for every layer (tests, benchmarks, runs
// without a checkpoint) that keep activations O(1) through the 14 layers: weights U(-a, a),
// a = sqrt(3 / (min(K, 9) * Cin)) (about a third of the 27 neighbours are active on LiDAR
// surfaces); BN gamma in [0.8, 1.2], beta and mean in [-0.1, 0.1], var in [0.5, 1.5].
std::vector<SparseLayerWeights> random_sparse_encoder_weights(
    const std::vector<SparseLayerSpec>& layers, uint32_t seed);

struct SparseEncoderLimits {
  // Sites a stage after the first may hold (the first holds max_voxels). Each stage's capacity
  // is min(this, the proven bound: previous capacity * the conv's fan-out, the grid's cells).
  // 0: 4 * max_voxels. The six KITTI frames grow by up to 2.15x at the first stride (reduced
  // 000005: 16833 -> 36247) and reach 74898 sites there from 40000 voxels (full 000005);
  // isolated voxels at random positions (rain, spray, sensor noise) grow by 1.5^3 = 3.375x on
  // average, which a 3x cap failed on (10 million random points, detector_limits_test).
  int max_sites = 0;
};

class SparseEncoder {
 public:
  SparseEncoder(rt::Context& context, const VoxelGridConfig& config,
                std::vector<SparseLayerSpec> layers, const std::vector<SparseLayerWeights>& weights,
                rt::BufferArena& arena, SparseEncoderLimits limits = {});

  // Called after each layer is enqueued (tests read the layer's output; it is valid once the
  // queue has finished): output rows [num_sites][out_stride].
  using LayerObserver =
      std::function<void(size_t layer, const rt::Buffer<float>& output, int num_sites)>;

  // Builds and uploads the frame's rulebooks, enqueues every layer and the densify. Returns
  // once enqueued; bev() is ready when the queue has finished. voxel_features:
  // [>= num_voxels][num_point_features] (VoxelFeatureEncoder::features()).
  void run(const VoxelSet& voxels, const rt::Buffer<float>& voxel_features,
           const LayerObserver& observer = {});

  // The host half of run(): builds every rulebook of the frame (no device work). run() calls
  // it; public so benchmarks can time it alone.
  void build_rulebooks(const VoxelSet& voxels);

  // [bev_shape().padded_size()] floats, CHW8.
  rt::Buffer<float> bev() const { return arena_.get(bev_); }
  const FeatureMapShape& bev_shape() const { return bev_shape_; }

  const std::vector<SparseLayerSpec>& layers() const { return layers_; }
  const SparseConv& conv(size_t layer) const { return *convs_.at(layer); }
  // Stage s holds the sites after s strided convs (stage 0: the voxels).
  int num_stages() const { return static_cast<int>(stages_.size()); }
  int input_stage(size_t layer) const { return plans_.at(layer).stage_in; }
  int output_stage(size_t layer) const { return plans_.at(layer).stage_out; }
  const sparse::SparseGrid& stage_grid(int stage) const { return stages_.at(stage).grid; }
  int site_capacity(int stage) const { return stages_.at(stage).capacity; }

  // Of the last run: the sites of a stage, the rulebook of a key.
  const sparse::SiteSet& sites(int stage) const { return stages_.at(stage).sites; }
  const sparse::Rulebook& rulebook(const std::string& key) const;
  // Wall-clock ms of the key's build in the last run (the sort of the voxels counts to the
  // first key); cpu = true: the thread's CPU ms instead (robust to a loaded machine).
  double rulebook_ms(const std::string& key, bool cpu = false) const;
  // Rulebook keys in build order.
  std::vector<std::string> rulebook_keys() const;

 private:
  struct Stage {
    sparse::SparseGrid grid;
    int capacity = 0;
    sparse::SiteSet sites;
    sparse::SortedSites sorted;
  };
  struct RulebookPlan {
    std::string key;
    bool submanifold = true;
    sparse::ConvGeometry geometry;
    int stage_in = 0;
    int stage_out = 0;
    rt::BufferId<int32_t> table;
    sparse::Rulebook rulebook;
    double build_ms = 0.0;
    double build_cpu_ms = 0.0;
  };
  struct LayerPlan {
    int stage_in = 0;
    int stage_out = 0;
    size_t rulebook = 0;    // index into rulebooks_
    int output_buffer = 0;  // 0 or 1: ping-pong
  };

  rt::Context& context_;
  rt::BufferArena& arena_;
  VoxelGridConfig config_;
  std::vector<SparseLayerSpec> layers_;
  std::vector<std::unique_ptr<SparseConv>> convs_;
  std::vector<LayerPlan> plans_;
  std::vector<RulebookPlan> rulebooks_;
  std::vector<Stage> stages_;
  sparse::RulebookBuilder builder_;
  std::array<rt::BufferId<float>, 2> features_;
  rt::BufferId<int32_t> bev_index_;
  rt::BufferId<float> bev_;
  FeatureMapShape bev_shape_;
  std::vector<int32_t> bev_index_host_;
  cl::Kernel bev_kernel_;
};

}  // namespace cn3d
