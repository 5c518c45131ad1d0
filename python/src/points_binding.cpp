// Point files and the procedural scene for Python: KITTI .bin files in and out, and synth(), the
// runtime's built-in street scene (docs/synthetic-scene.md) with its labelled objects.
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <stdexcept>
#include <string>

#include "host/io/point_cloud.h"
#include "host/kitti/calib.h"
#include "host/kitti/label.h"
#include "host/synth/scene.h"
#include "host/synth/scene_labels.h"
#include "python/src/bindings.h"

namespace cn3d::python {
using namespace pybind11::literals;
namespace {

py::object to_array(PointCloud cloud) {
  const auto rows = static_cast<py::ssize_t>(cloud.size());
  const auto cols = static_cast<py::ssize_t>(cloud.num_features);
  return to_numpy(std::move(cloud.values), {rows, cols});
}

py::dict object_dict(const SceneObject& o) {
  return py::dict("type"_a = o.type, "x"_a = o.x, "y"_a = o.y, "z"_a = o.z, "l"_a = o.l,
                  "w"_a = o.w, "h"_a = o.h, "yaw"_a = o.yaw, "occluded"_a = o.occluded,
                  "returns"_a = o.returns);
}

}  // namespace

void bind_points(py::module_& m) {
  // The CLI's reader: the same checks (missing, empty, ragged, too large: RuntimeError naming
  // the file) and the same NaN/Inf policy (such points dropped, their count returned).
  m.def(
      "read_point_file",
      [](const std::filesystem::path& path, int num_features) {
        PointCloud cloud = read_point_file(path, num_features);
        const size_t dropped = cloud.non_finite_dropped;
        return py::make_tuple(to_array(std::move(cloud)), dropped);
      },
      "path"_a, "num_features"_a = 4);
  m.def(
      "write_point_file",
      [](const std::filesystem::path& path, const py::handle& points) {
        const InputArray<float> in = input_array_f32(points, "points", 2);
        if (in.info.shape[1] < 3)
          throw py::value_error("points must have shape [N, F] with F >= 3");
        PointCloud cloud;
        cloud.num_features = static_cast<int>(in.info.shape[1]);
        cloud.values.assign(in.values.begin(), in.values.end());
        write_point_file(path, cloud);
      },
      "path"_a, "points"_a);
  m.def(
      "synth",
      [](uint64_t seed, int num_features, bool camera_view) {
        SceneOptions options;
        options.seed = seed;
        options.num_features = num_features;
        options.camera_view = camera_view;
        options.objects_ahead = camera_view;  // as `centernet3d synth --view`
        SyntheticScene scene;
        {
          py::gil_scoped_release release;
          scene = make_synthetic_scene(options);
        }
        py::list objects;
        for (const SceneObject& object : scene.objects) objects.append(object_dict(object));
        py::list labels;
        for (const kitti::Object& label :
             scene_labels(scene.objects, synthetic_calib(), kSyntheticImageSize))
          labels.append(kitti::format_line(label));
        return py::dict("points"_a = to_array(std::move(scene.points)), "objects"_a = objects,
                        "kitti_labels"_a = labels,
                        "kitti_calib"_a = kitti::format_calib(synthetic_calib()));
      },
      "seed"_a = 0, "num_features"_a = 4, "camera_view"_a = true);
}

}  // namespace cn3d::python
