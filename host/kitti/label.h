// KITTI object label files (label_2 ground truth, 15 columns; detection results, 16 columns with
// the score last), in the camera frame of the devkit: location is the bottom center of the box,
// dims are h w l metres, rotation_y about the camera's y axis (pointing down).
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace cn3d::kitti {

// Values are doubles, as the devkit and the Python evaluators parse them: two scores that differ
// beyond float precision must keep their order, or the evaluation's matching changes.
struct Object {
  std::string type;                    // Car, Van, Truck, Pedestrian, Person_sitting, Cyclist,
                                       // Tram, Misc or DontCare
  double truncated = 0.0;              // 0 (fully visible) .. 1; -1 where unknown
  int occluded = 0;                    // 0 visible, 1 partly, 2 largely occluded, 3 unknown
  double alpha = 0.0;                  // observation angle, radians
  std::array<double, 4> bbox{};        // left, top, right, bottom, image pixels
  std::array<double, 3> dimensions{};  // h, w, l metres
  std::array<double, 3> location{};    // x, y, z metres, camera frame, bottom center
  double rotation_y = 0.0;             // radians, [-pi, pi]
  std::optional<double> score;         // detections only
};

// Parses one line. `where` ("file:line") prefixes the error of a malformed line: wrong column
// count, a type with bytes outside printable ASCII, a non-number, a non-finite value.
Object parse_line(std::string_view line, const std::string& where);

// Every object of a file's text (lines split at '\n', blank lines skipped); errors name
// `source`:line.
std::vector<Object> parse_file(std::string_view text, const std::string& source);
// Reads a file and parses it with parse_file. Missing file: std::runtime_error naming it.
std::vector<Object> read_file(const std::filesystem::path& path);

// One line in the devkit's format (two decimals as the KITTI tools write; score with four).
std::string format_line(const Object& object);

void write_file(const std::filesystem::path& path, const std::vector<Object>& objects);

}  // namespace cn3d::kitti
