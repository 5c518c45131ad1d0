// KITTI result files and the KITTI evaluation for Python: the CLI's `detect --format kitti`
// export and `eval`, on the same code.
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "host/eval/kitti_eval.h"
#include "host/eval/report.h"
#include "host/kitti/calib.h"
#include "host/kitti/export.h"
#include "host/kitti/label.h"
#include "python/src/bindings.h"

namespace cn3d::python {
using namespace pybind11::literals;

void bind_tools(py::module_& m) {
  // One frame's boxes (the arrays Detector.detect returns) as KITTI label_2 result lines, in the
  // camera frame of `calib_path`'s calibration, 2D boxes clipped to the image.
  m.def(
      "kitti_lines",
      [](const py::handle& class_index_array, const py::handle& score_array,
         const py::handle& box_array, const std::vector<std::string>& classes,
         const std::filesystem::path& calib_path, int image_width, int image_height) {
        const auto class_index = input_array_i32(class_index_array, "class_index", 1);
        const auto score = input_array_f32(score_array, "score", 1);
        const auto box = input_array_f32(box_array, "box", 2);
        const py::ssize_t n = class_index.rows();
        if (score.rows() != n || box.rows() != n || box.info.shape[1] != 7)
          throw py::value_error("class_index [K], score [K] and box [K, 7] must agree");
        if (image_width <= 0 || image_height <= 0)
          throw py::value_error("the image size must be positive");
        std::vector<Box> boxes(static_cast<size_t>(n));
        for (py::ssize_t i = 0; i < n; ++i) {
          Box& b = boxes[static_cast<size_t>(i)];
          const auto row = static_cast<size_t>(i);
          b.cls = class_index.values[row];
          if (b.cls < 0 || static_cast<size_t>(b.cls) >= classes.size())
            throw py::value_error("class index " + std::to_string(b.cls) + " has no name");
          b.score = score.values[row];
          const float* v = box.values.data() + row * 7;
          b.x = v[0], b.y = v[1], b.z = v[2], b.l = v[3], b.w = v[4], b.h = v[5], b.yaw = v[6];
        }
        const kitti::Calib calib = kitti::read_calib(calib_path);
        std::vector<std::string> lines;
        for (const auto& object :
             kitti::export_boxes(boxes, calib, {image_width, image_height}, classes))
          lines.push_back(kitti::format_line(object));
        return lines;
      },
      "class_index"_a, "score"_a, "box"_a, "classes"_a, "calib_path"_a, "image_width"_a = 1242,
      "image_height"_a = 375);

  // `centernet3d eval`: KITTI AP of result files against label_2 files; the JSON it writes with
  // --output, as a dict.
  m.def(
      "evaluate",
      [](const std::filesystem::path& labels, const std::filesystem::path& detections,
         const std::vector<std::string>& classes, std::optional<std::vector<std::string>> frames) {
        for (const auto& name : classes) eval::class_spec(name);  // unknown names fail first
        std::string json;
        {
          py::gil_scoped_release release;
          const auto ids = frames ? *frames : eval::frames_in(labels);
          if (ids.empty()) throw std::runtime_error("no label files in " + labels.string());
          json = eval::to_json(eval::evaluate(eval::load_frames(labels, detections, ids), classes))
                     .dump();
        }
        return py::module_::import("json").attr("loads")(json);
      },
      "labels"_a, "detections"_a, "classes"_a = std::vector<std::string>{"Car"},
      "frames"_a = py::none());
}

}  // namespace cn3d::python
