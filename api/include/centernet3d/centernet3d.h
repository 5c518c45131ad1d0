// The installed C++ API of centernet3d-cl (find_package(centernet3d), target
// centernet3d::centernet3d): a model file and an OpenCL device in, boxes out. Standard C++ only;
// OpenCL and the runtime's internals stay inside libcenternet3d (docs/install.md).
//
//   centernet3d::Detector detector("kitti-car-small.safetensors", {.device = "gpu"});
//   const auto points = centernet3d::read_point_file("000000.bin", detector.num_point_features());
//   for (const centernet3d::Box& box : detector.detect(points,
//   detector.num_point_features()).boxes)
//     ...  // LiDAR frame, geometric centre, l along the heading, yaw counter-clockwise from +x
//
// Errors are exceptions derived from std::runtime_error (bad files, device failures, with the
// OpenCL error name) or std::invalid_argument (bad input), with the message the CLI prints.
// One Detector serializes its detect() calls; use one per thread for parallel work.
#pragma once

#include <array>
#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

// What libcenternet3d exports: this header's API and nothing else (it is built with hidden
// visibility, its static parts with --exclude-libs).
#define CENTERNET3D_EXPORT __attribute__((visibility("default")))

namespace centernet3d {

struct Box {
  int class_index = 0;  // into Detector::classes()
  std::string class_name;
  float score = 0.0f;
  float x = 0.0f, y = 0.0f, z = 0.0f;            // metres, geometric centre, LiDAR frame
  float l = 0.0f, w = 0.0f, h = 0.0f;            // metres, l along the heading
  float yaw = 0.0f;                              // radians, counter-clockwise from +x, [-pi, pi)
  std::optional<std::array<float, 2>> velocity;  // m/s, for models that regress it
};

struct Detection {
  std::vector<Box> boxes;  // score descending
  // Wall milliseconds per stage (voxelize, voxel_features, sparse_encoder, backbone, head,
  // decode), in execution order.
  std::vector<std::pair<std::string, double>> timing_ms;
  size_t points_in = 0, points_kept = 0;
  int num_voxels = 0;
};

struct DetectorOptions {
  std::string device;  // "cpu", "gpu", "P:D", a name part; empty: $CN3D_DEVICE, else first GPU
  std::optional<float> score_threshold;  // override the model config's
  std::optional<int> top_k;              // override the model config's
};

class CENTERNET3D_EXPORT Detector {
 public:
  // Reads and validates the model file, builds every kernel and allocates every device buffer.
  explicit Detector(const std::filesystem::path& model_file, const DetectorOptions& options = {});
  ~Detector();
  Detector(Detector&&) noexcept;
  Detector& operator=(Detector&&) noexcept;

  // `points`: N * num_features float32 values, point-major, read in place. num_features must be
  // num_point_features(); NaN/Inf coordinates fall outside the range and are dropped.
  Detection detect(std::span<const float> points, int num_features);

  int num_point_features() const;
  const std::vector<std::string>& classes() const;
  std::string device() const;  // "0:0 pthread-... (CPU, Portable Computing Language)"

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Every OpenCL device, one summary line each, as `centernet3d devices` lists them.
CENTERNET3D_EXPORT std::vector<std::string> devices();

// A KITTI-style .bin file (float32 records of num_features values), NaN/Inf points dropped.
// Errors name the file.
CENTERNET3D_EXPORT std::vector<float> read_point_file(const std::filesystem::path& path,
                                                      int num_features = 4);

}  // namespace centernet3d
