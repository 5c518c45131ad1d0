// The public C++ API of centernet3d-cl: a model file and a device in, boxes out.
//
//   cn3d::Detector detector("kitti-car.safetensors", {.device = "gpu"});
//   cn3d::PointCloud cloud = cn3d::read_point_file("000000.bin");
//   cn3d::Detection result = detector.detect(cloud);
//   for (const cn3d::Box& box : result.boxes) ...  // LiDAR frame, geometric center, yaw CCW
//
// Construction does all the preparation: the model file is read and validated, BatchNorms are
// folded, weights repacked, kernels built and every device buffer allocated (sized for the
// config's max voxels). detect() allocates no device memory.
//
// Errors: bad input (wrong feature count) throws std::invalid_argument and changes nothing. A
// device failure during detect() (out of memory or resources mid-frame, a lost device) throws
// rt::ClError with the CL error name; the frame is lost, and the Detector drains its queue: if
// the queue still works it stays usable (every frame rewrites every buffer it reads, so nothing
// of the failed frame survives), otherwise usable() turns false and every later detect() throws
// std::runtime_error saying why. All kernels are built in the constructor, so a failed build
// (ClError with the build log) means there is no Detector rather than a half-built one.
//
// Thread safety: one Detector owns one OpenCL queue and one set of buffers, so detect() calls on
// the same Detector are serialized by an internal mutex (safe, but not parallel). For parallel
// inference create one Detector per thread; Detectors share nothing.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "host/decode/boxes.h"
#include "host/io/point_cloud.h"
#include "host/model/model_file.h"
#include "host/network/network.h"
#include "runtime/context.h"
#include "runtime/device.h"
#include "runtime/program_cache.h"

namespace cn3d {

struct DetectorOptions {
  std::string device;      // selector (cpu, gpu, P:D, name part); empty: $CN3D_DEVICE, else default
  bool profiling = false;  // per-kernel device timing (kernel_timings())
  bool enable_dump = false;              // allow detect(cloud, &dump)
  std::optional<float> score_threshold;  // override the model config's
  std::optional<int> top_k;              // override the model config's
  std::string extra_build_options;       // appended to every kernel build (rt::Context::Options)
  // Program binaries cached across processes (runtime/program_cache.h); empty: none. Default:
  // rt::ProgramCache::default_dir() ($CN3D_PROGRAM_CACHE_DIR, else ~/.cache/centernet3d-cl).
  std::optional<std::filesystem::path> program_cache_dir;
  MemoryPlan memory;  // device buffer layout (host/network/network.h); results do not depend on it
};

// Where constructing a Detector went, in milliseconds.
struct StartupTimes {
  // Read and validate the model file (0 when given a Model), on a second thread while the device
  // opens: the two overlap, so their sum is more than they took.
  double model_read = 0.0;
  double device = 0.0;    // find the device, create its context and queue
  double programs = 0.0;  // kernel programs: builds from source and loads from the cache
  double prepare = 0.0;   // the ops: BatchNorm folding, weight repacking and upload, planning
  double allocate = 0.0;  // the activation buffers
  rt::ProgramCache::Stats program_stats;
  double wall = 0.0;  // the whole constructor, end to end
  double total() const { return wall; }
};

class Detector {
 public:
  explicit Detector(const std::filesystem::path& model_file, const DetectorOptions& options = {});
  explicit Detector(const Model& model, const DetectorOptions& options = {});
  ~Detector();

  // Points with the model's number of features per point (a PointCloud, or a view of the
  // caller's memory, read in place). With `dump` (needs options.enable_dump), every
  // intermediate tensor is appended to it.
  Detection detect(PointCloudView cloud, std::vector<DumpTensor>* dump = nullptr);

  const ModelConfig& config() const { return network_->config(); }
  const rt::DeviceInfo& device() const { return context_->device(); }
  // False after a device error that left the queue unusable; detect() then throws.
  bool usable() const;
  // Device buffers allocated since construction, and their bytes: constant after construction
  // (the soak and the tests check it).
  size_t device_allocation_count() const { return context_->allocation_count(); }
  size_t device_allocated_bytes() const { return context_->allocated_bytes(); }
  // Device bytes held now (every live buffer), by kind; and the arena's allocations.
  DeviceMemory device_memory() const { return network_->device_memory(); }
  std::string memory_report() const { return network_->memory_report(); }
  // Where construction spent its time.
  const StartupTimes& startup() const { return startup_; }
  // The context the Detector runs on, for tools and tests (e.g. Context::inject_enqueue_failure).
  rt::Context& context() { return *context_; }
  // Per-kernel device time since construction (needs options.profiling).
  std::map<std::string, rt::KernelTiming> kernel_timings();

 private:
  void open_device(const DetectorOptions& options);
  void build_network(const Model& model, const DetectorOptions& options);

  StartupTimes startup_;
  std::unique_ptr<rt::Context> context_;
  std::unique_ptr<Network> network_;  // destroyed before the context it runs on
  mutable std::mutex mutex_;
  std::string failure_;  // why the Detector is unusable; empty while it is usable
};

}  // namespace cn3d
