// The CenterNet3D network on one device: every op of the model, prepared once (weights folded
// and repacked, kernels built, every device buffer planned in one arena and allocated), then run
// frame after frame with no device allocation. A list of op calls driven by the model's
// topology (host/model/model_config.h make_topology).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "host/decode/boxes.h"
#include "host/io/point_cloud.h"
#include "host/model/model_file.h"
#include "host/ops/conv2d.h"
#include "host/ops/conv_transpose2d.h"
#include "host/ops/deform_conv2d.h"
#include "host/ops/head.h"
#include "host/ops/kswarp_peaks.h"
#include "host/ops/voxel_features.h"
#include "host/sparse/sparse_encoder.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"

namespace cn3d {

// Wall time of one stage of a frame, in milliseconds (host work plus the device work it
// enqueued: the queue is drained at each stage boundary).
struct StageTime {
  std::string stage;
  double ms = 0.0;
};

// An intermediate tensor for `detect --dump`: float32 in plain C,H,W (or N,C) order.
struct DumpTensor {
  std::string name;
  std::vector<int64_t> shape;
  std::vector<float> values;
};

// One frame's result: what Network::run returns and Detector::detect hands to its users.
struct Detection {
  std::vector<Box> boxes;          // score descending, then class, row, col
  std::vector<StageTime> timing;   // per stage, ms, in execution order (Network::kStages)
  VoxelizationStats voxelization;  // points kept and dropped, and why
  int num_voxels = 0;
  size_t candidates = 0;  // peaks above the threshold before top-K
  double total_ms() const;
};

class Network {
 public:
  // Stage names of Detection::timing, in order.
  static constexpr const char* kStages[] = {"voxelize", "voxel_features", "sparse_encoder",
                                            "backbone", "head",           "decode"};

  // Prepares every op for `model` on `context`. plan_dump: also keep the confidence map so
  // run() can fill a dump.
  Network(rt::Context& context, const Model& model, bool plan_dump);
  ~Network();
  Network(const Network&) = delete;
  Network& operator=(const Network&) = delete;

  // Runs one frame. With `dump`, appends every intermediate tensor (needs plan_dump).
  Detection run(const PointCloud& cloud, std::vector<DumpTensor>* dump = nullptr);

  void set_score_threshold(float threshold);
  void set_top_k(int top_k);
  const ModelConfig& config() const { return config_; }
  size_t planned_device_bytes() const { return arena_.planned_bytes(); }

 private:
  struct Ops;
  rt::Context& context_;
  ModelConfig config_;
  Topology topology_;
  rt::BufferArena arena_;
  std::unique_ptr<Ops> ops_;
  bool plan_dump_;
  VoxelSet voxels_;
};

}  // namespace cn3d
