// Detector and devices() for Python. detect() reads a float32 [N, F] C-contiguous NumPy array in
// place (no copy) with the GIL released, so Detectors in several Python threads run at once;
// anything else is refused with the conversion to make, never copied behind the caller's back.
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>

#include "host/network/detector.h"
#include "python/src/bindings.h"
#include "runtime/device.h"

namespace cn3d::python {
using namespace pybind11::literals;
namespace {

// The checks that need the GIL (type, dtype, shape, layout); the values are checked later.
InputArray<float> points_array(const py::handle& points, int features) {
  InputArray<float> in = input_array_f32(points, "points", 2);
  const auto& shape = in.info.shape;
  if (shape[1] != features)
    throw py::value_error("the model expects " + std::to_string(features) +
                          " features per point, points has shape [" + std::to_string(shape[0]) +
                          ", " + std::to_string(shape[1]) + "]");
  if (shape[0] == 0)
    throw py::value_error("points is empty (shape [0, " + std::to_string(features) + "])");
  return in;
}

// NaN or Inf anywhere is refused (the point-file reader drops such points and counts them; an
// array comes from the caller, who decides what a missing value means).
void check_finite(const PointCloudView& cloud) {
  for (size_t i = 0; i < cloud.values.size(); ++i)
    if (!std::isfinite(cloud.values[i])) {
      const size_t f = static_cast<size_t>(cloud.num_features);
      throw std::invalid_argument(
          "points[" + std::to_string(i / f) + ", " + std::to_string(i % f) + "] is " +
          std::to_string(cloud.values[i]) +
          ": drop non-finite points first, e.g. points[np.isfinite(points).all(axis=1)]");
    }
}

py::dict to_python(const Detection& detection) {
  const size_t n = detection.boxes.size();
  const auto rows = static_cast<py::ssize_t>(n);
  std::vector<int32_t> cls(n);
  std::vector<float> score(n), box(n * 7), velocity;
  const bool has_velocity = n > 0 && detection.boxes.front().has_velocity;
  if (has_velocity) velocity.resize(n * 2);
  for (size_t i = 0; i < n; ++i) {
    const Box& b = detection.boxes[i];
    cls[i] = b.cls;
    score[i] = b.score;
    const float values[7] = {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw};
    std::copy(values, values + 7, box.begin() + static_cast<std::ptrdiff_t>(i * 7));
    if (has_velocity) {
      velocity[i * 2] = b.velocity[0];
      velocity[i * 2 + 1] = b.velocity[1];
    }
  }
  py::list timing;
  for (const StageTime& stage : detection.timing)
    timing.append(py::make_tuple(stage.stage, stage.ms));
  const VoxelizationStats& v = detection.voxelization;
  py::dict voxelization("points_in"_a = v.points_in, "points_kept"_a = v.points_kept,
                        "out_of_range"_a = v.out_of_range, "voxel_full"_a = v.voxel_full,
                        "dropped_at_voxel_cap"_a = v.dropped_at_voxel_cap);
  py::object velocity_array = py::none();
  if (has_velocity) velocity_array = to_numpy(std::move(velocity), {rows, 2});
  return py::dict("class_index"_a = to_numpy(std::move(cls), {rows}),
                  "score"_a = to_numpy(std::move(score), {rows}),
                  "box"_a = to_numpy(std::move(box), {rows, 7}), "velocity"_a = velocity_array,
                  "timing"_a = timing, "voxelization"_a = voxelization,
                  "num_voxels"_a = detection.num_voxels, "candidates"_a = detection.candidates);
}

py::dict device_dict(const rt::DeviceInfo& info) {
  return py::dict(
      "index"_a = std::to_string(info.platform_index) + ":" + std::to_string(info.device_index),
      "name"_a = info.name, "platform"_a = info.platform_name, "type"_a = info.type_name(),
      "compute_units"_a = info.compute_units, "global_memory_bytes"_a = info.global_memory_bytes,
      "summary"_a = info.summary());
}

}  // namespace

void bind_detector(py::module_& m) {
  py::class_<Detector>(m, "Detector")
      .def(py::init([](const std::string& model_path, std::optional<std::string> device,
                       std::optional<float> score_threshold, std::optional<int> top_k) {
             DetectorOptions options;
             options.device = device.value_or("");
             options.score_threshold = score_threshold;
             options.top_k = top_k;
             py::gil_scoped_release release;  // kernel builds take a while
             return std::make_unique<Detector>(model_path, options);
           }),
           "model_path"_a, "device"_a = py::none(), "score_threshold"_a = py::none(),
           "top_k"_a = py::none())
      .def(
          "detect",
          [](Detector& detector, const py::handle& points) {
            const InputArray<float> in =
                points_array(points, detector.config().voxel.num_point_features);
            const PointCloudView cloud(in.values, static_cast<int>(in.info.shape[1]));
            Detection detection;
            {
              py::gil_scoped_release release;
              check_finite(cloud);
              detection = detector.detect(cloud);
            }
            return to_python(detection);
          },
          "points"_a)
      .def_property_readonly("classes", [](const Detector& d) { return d.config().classes; })
      .def_property_readonly("num_point_features",
                             [](const Detector& d) { return d.config().voxel.num_point_features; })
      .def_property_readonly("model_name", [](const Detector& d) { return d.config().name; })
      .def_property_readonly("score_threshold",
                             [](const Detector& d) { return d.config().decode.score_threshold; })
      .def_property_readonly("top_k", [](const Detector& d) { return d.config().decode.top_k; })
      .def_property_readonly("device", [](const Detector& d) { return device_dict(d.device()); })
      .def_property_readonly("usable", &Detector::usable);

  m.def("devices", [] {
    py::list out;
    for (const auto& info : rt::list_devices()) out.append(device_dict(info));
    return out;
  });
  m.def(
      "selected_device",
      [](std::optional<std::string> selector) {
        return device_dict(
            rt::select_device(rt::list_devices(), rt::device_selector(selector.value_or(""))));
      },
      "device"_a = py::none());
}

}  // namespace cn3d::python
