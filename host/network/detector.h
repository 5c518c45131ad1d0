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

namespace cn3d {

struct DetectorOptions {
  std::string device;      // selector (cpu, gpu, P:D, name part); empty: $CN3D_DEVICE, else default
  bool profiling = false;  // per-kernel device timing (kernel_timings())
  bool enable_dump = false;              // allow detect(cloud, &dump)
  std::optional<float> score_threshold;  // override the model config's
  std::optional<int> top_k;              // override the model config's
};

class Detector {
 public:
  explicit Detector(const std::filesystem::path& model_file, const DetectorOptions& options = {});
  explicit Detector(const Model& model, const DetectorOptions& options = {});
  ~Detector();

  // Points with the model's number of features per point. With `dump` (needs
  // options.enable_dump), every intermediate tensor is appended to it.
  Detection detect(const PointCloud& cloud, std::vector<DumpTensor>* dump = nullptr);

  const ModelConfig& config() const { return network_->config(); }
  const rt::DeviceInfo& device() const { return context_->device(); }
  // Per-kernel device time since construction (needs options.profiling).
  std::map<std::string, rt::KernelTiming> kernel_timings();

 private:
  void prepare(const Model& model, const DetectorOptions& options);

  std::unique_ptr<rt::Context> context_;
  std::unique_ptr<Network> network_;
  std::mutex mutex_;
};

}  // namespace cn3d
