// libcenternet3d: the installed API (include/centernet3d/centernet3d.h) over cn3d::Detector.
#include "centernet3d/centernet3d.h"

#include "host/io/point_cloud.h"
#include "host/network/detector.h"
#include "runtime/device.h"

namespace centernet3d {

namespace {

cn3d::DetectorOptions internal_options(const DetectorOptions& options) {
  cn3d::DetectorOptions out;
  out.device = options.device;
  out.score_threshold = options.score_threshold;
  out.top_k = options.top_k;
  return out;
}

}  // namespace

struct Detector::Impl {
  Impl(const std::filesystem::path& model_file, const DetectorOptions& options)
      : detector(model_file, internal_options(options)) {}
  cn3d::Detector detector;
};

Detector::Detector(const std::filesystem::path& model_file, const DetectorOptions& options)
    : impl_(std::make_unique<Impl>(model_file, options)) {}

Detector::~Detector() = default;
Detector::Detector(Detector&&) noexcept = default;
Detector& Detector::operator=(Detector&&) noexcept = default;

Detection Detector::detect(std::span<const float> points, int num_features) {
  const cn3d::Detection result = impl_->detector.detect(cn3d::PointCloudView(points, num_features));
  const auto& names = classes();
  Detection out;
  for (const cn3d::Box& b : result.boxes) {
    Box& box = out.boxes.emplace_back();
    box.class_index = b.cls;
    box.class_name = names.at(static_cast<size_t>(b.cls));
    box.score = b.score;
    box.x = b.x, box.y = b.y, box.z = b.z, box.l = b.l, box.w = b.w, box.h = b.h, box.yaw = b.yaw;
    if (b.has_velocity) box.velocity = b.velocity;
  }
  for (const cn3d::StageTime& stage : result.timing)
    out.timing_ms.emplace_back(stage.stage, stage.ms);
  out.points_in = result.voxelization.points_in;
  out.points_kept = result.voxelization.points_kept;
  out.num_voxels = result.num_voxels;
  return out;
}

int Detector::num_point_features() const {
  return impl_->detector.config().voxel.num_point_features;
}
const std::vector<std::string>& Detector::classes() const {
  return impl_->detector.config().classes;
}
std::string Detector::device() const { return impl_->detector.device().summary(); }

std::vector<std::string> devices() {
  std::vector<std::string> out;
  for (const auto& info : cn3d::rt::list_devices()) out.push_back(info.summary());
  return out;
}

std::vector<float> read_point_file(const std::filesystem::path& path, int num_features) {
  return cn3d::read_point_file(path, num_features).values;
}

}  // namespace centernet3d
