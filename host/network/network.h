// The CenterNet3D network on one device: every op of the model, prepared once (weights folded
// and repacked, kernels built, every device buffer planned in one arena and allocated), then run
// frame after frame with no device allocation. A list of op calls driven by the model's
// topology (host/model/model_config.h make_topology).
#pragma once

#include <climits>
#include <cstddef>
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

// How the Network lays out its device buffers. The defaults are the memory plan of
// docs/benchmarks.md ("Device memory"); {false, INT_MAX} is the plan before it (every buffer
// its own allocation, the head in one piece), kept for A/B tests: results are bit-identical.
struct MemoryPlan {
  bool share = true;        // buffers of stages that never run at once share memory
  int head_strip_rows = 0;  // Head max_strip_rows (0: the Head's default)
  // Head fuse_epilogue: the 1x1s inside the Winograd output transform, no hidden map
  // (host/ops/head.h); false keeps the separate hidden map and 1x1 pass. Same results.
  bool fuse_head_epilogue = true;
};

// Device bytes a Network holds, by kind.
struct DeviceMemory {
  size_t total = 0;                 // every live buffer of the context
  size_t activations = 0;           // the arena's allocations (after sharing)
  size_t activations_unshared = 0;  // the same buffers, each on its own
  size_t scratch = 0;               // rt::Context::scratch (Winograd V and M)
  size_t other() const { return total - activations - scratch; }  // weights, tables
};

class Network {
 public:
  // Stage names of Detection::timing, in order.
  static constexpr const char* kStages[] = {"voxelize", "voxel_features", "sparse_encoder",
                                            "backbone", "head",           "decode"};

  // Prepares every op for `model` on `context`. plan_dump: also keep the confidence map so
  // run() can fill a dump.
  Network(rt::Context& context, const Model& model, bool plan_dump, const MemoryPlan& memory = {});
  ~Network();
  Network(const Network&) = delete;
  Network& operator=(const Network&) = delete;

  // Runs one frame. With `dump`, appends every intermediate tensor (needs plan_dump).
  Detection run(PointCloudView cloud, std::vector<DumpTensor>* dump = nullptr);

  void set_score_threshold(float threshold);
  void set_top_k(int top_k);
  const ModelConfig& config() const { return config_; }
  size_t planned_device_bytes() const { return arena_.planned_bytes(); }
  DeviceMemory device_memory() const;
  // The arena's allocations and the buffers in each ("bytes: name, name" lines).
  std::string memory_report() const { return arena_.report(); }
  // Milliseconds of the constructor spent allocating the arena.
  double allocate_ms() const { return allocate_ms_; }

 private:
  struct Ops;
  rt::Context& context_;
  ModelConfig config_;
  Topology topology_;
  rt::BufferArena arena_;
  std::unique_ptr<Ops> ops_;
  bool plan_dump_;
  double allocate_ms_ = 0.0;
  VoxelSet voxels_;
};

}  // namespace cn3d
