#include "host/kitti/label.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <stdexcept>

namespace cn3d::kitti {
namespace {

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t pos = 0;
  while (pos < line.size()) {
    const size_t start = line.find_first_not_of(" \t\r", pos);
    if (start == std::string_view::npos) break;
    size_t end = line.find_first_of(" \t\r", start);
    if (end == std::string_view::npos) end = line.size();
    fields.push_back(line.substr(start, end - start));
    pos = end;
  }
  return fields;
}

float parse_float(std::string_view text, const std::string& where, const char* field) {
  float value = 0.0f;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size() || !std::isfinite(value))
    throw std::runtime_error(where + ": " + field + " is not a finite number: '" +
                             std::string(text) + "'");
  return value;
}

}  // namespace

Object parse_line(std::string_view line, const std::string& where) {
  const auto fields = split_fields(line);
  if (fields.size() != 15 && fields.size() != 16)
    throw std::runtime_error(where + ": expected 15 (label) or 16 (detection) columns, got " +
                             std::to_string(fields.size()));
  Object object;
  object.type = std::string(fields[0]);
  object.truncated = parse_float(fields[1], where, "truncated");
  const float occluded = parse_float(fields[2], where, "occluded");
  if (occluded != std::floor(occluded) || occluded < -1.0f || occluded > 3.0f)
    throw std::runtime_error(where + ": occluded must be an integer in -1..3");
  object.occluded = static_cast<int>(occluded);
  object.alpha = parse_float(fields[3], where, "alpha");
  static const char* bbox_names[] = {"bbox left", "bbox top", "bbox right", "bbox bottom"};
  for (int i = 0; i < 4; ++i) object.bbox[i] = parse_float(fields[4 + i], where, bbox_names[i]);
  static const char* dim_names[] = {"height", "width", "length"};
  for (int i = 0; i < 3; ++i)
    object.dimensions[i] = parse_float(fields[8 + i], where, dim_names[i]);
  static const char* loc_names[] = {"location x", "location y", "location z"};
  for (int i = 0; i < 3; ++i) object.location[i] = parse_float(fields[11 + i], where, loc_names[i]);
  object.rotation_y = parse_float(fields[14], where, "rotation_y");
  if (fields.size() == 16) object.score = parse_float(fields[15], where, "score");
  return object;
}

std::vector<Object> read_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("label file " + path.string() + ": cannot be opened");
  std::vector<Object> objects;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    objects.push_back(parse_line(line, path.string() + ":" + std::to_string(number)));
  }
  return objects;
}

std::string format_line(const Object& o) {
  char buffer[512];
  int n = std::snprintf(buffer, sizeof buffer,
                        "%s %.2f %d %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f %.2f",
                        o.type.c_str(), static_cast<double>(o.truncated), o.occluded,
                        static_cast<double>(o.alpha), static_cast<double>(o.bbox[0]),
                        static_cast<double>(o.bbox[1]), static_cast<double>(o.bbox[2]),
                        static_cast<double>(o.bbox[3]), static_cast<double>(o.dimensions[0]),
                        static_cast<double>(o.dimensions[1]), static_cast<double>(o.dimensions[2]),
                        static_cast<double>(o.location[0]), static_cast<double>(o.location[1]),
                        static_cast<double>(o.location[2]), static_cast<double>(o.rotation_y));
  std::string line(buffer, static_cast<size_t>(std::max(n, 0)));
  if (o.score) {
    std::snprintf(buffer, sizeof buffer, " %.4f", static_cast<double>(*o.score));
    line += buffer;
  }
  return line;
}

void write_file(const std::filesystem::path& path, const std::vector<Object>& objects) {
  std::ofstream out(path, std::ios::trunc);
  if (!out) throw std::runtime_error("cannot write label file " + path.string());
  for (const auto& object : objects) out << format_line(object) << '\n';
  if (!out) throw std::runtime_error("write failed for label file " + path.string());
}

}  // namespace cn3d::kitti
