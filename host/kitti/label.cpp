#include "host/kitti/label.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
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

// Doubles, not floats: see Object.
double parse_number(std::string_view text, const std::string& where, const char* field) {
  double value = 0.0;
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
  // Printable ASCII only: a NUL or control byte would not survive format_line (C strings).
  for (const char c : fields[0])
    if (c < '!' || c > '~')
      throw std::runtime_error(where + ": type contains a byte that is not printable ASCII");
  Object object;
  object.type = std::string(fields[0]);
  object.truncated = parse_number(fields[1], where, "truncated");
  const double occluded = parse_number(fields[2], where, "occluded");
  if (occluded != std::floor(occluded) || occluded < -1.0 || occluded > 3.0)
    throw std::runtime_error(where + ": occluded must be an integer in -1..3");
  object.occluded = static_cast<int>(occluded);
  object.alpha = parse_number(fields[3], where, "alpha");
  static const char* bbox_names[] = {"bbox left", "bbox top", "bbox right", "bbox bottom"};
  for (int i = 0; i < 4; ++i) object.bbox[i] = parse_number(fields[4 + i], where, bbox_names[i]);
  static const char* dim_names[] = {"height", "width", "length"};
  for (int i = 0; i < 3; ++i)
    object.dimensions[i] = parse_number(fields[8 + i], where, dim_names[i]);
  static const char* loc_names[] = {"location x", "location y", "location z"};
  for (int i = 0; i < 3; ++i)
    object.location[i] = parse_number(fields[11 + i], where, loc_names[i]);
  object.rotation_y = parse_number(fields[14], where, "rotation_y");
  if (fields.size() == 16) object.score = parse_number(fields[15], where, "score");
  return object;
}

std::vector<Object> parse_file(std::string_view text, const std::string& source) {
  std::vector<Object> objects;
  size_t line_start = 0;
  for (int number = 1; line_start < text.size(); ++number) {
    size_t line_end = text.find('\n', line_start);
    if (line_end == std::string_view::npos) line_end = text.size();
    const std::string_view line = text.substr(line_start, line_end - line_start);
    line_start = line_end + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    objects.push_back(parse_line(line, source + ":" + std::to_string(number)));
  }
  return objects;
}

std::vector<Object> read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("label file " + path.string() + ": cannot be opened");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw std::runtime_error("label file " + path.string() + ": read error");
  return parse_file(text.str(), path.string());
}

std::string format_line(const Object& o) {
  // Field by field: a whole-line buffer overflowed on long type names or huge (finite) values.
  std::string line = o.type;
  const auto add = [&line](double value, int decimals) {
    char field[320];  // " %.4f" of any finite double: at most 1 + 1 + 309 + 5 characters
    const int n = std::snprintf(field, sizeof field, " %.*f", decimals, value);
    line.append(field, static_cast<size_t>(std::clamp(n, 0, static_cast<int>(sizeof field) - 1)));
  };
  add(o.truncated, 2);
  line += ' ';
  line += std::to_string(o.occluded);
  add(o.alpha, 2);
  for (const double v : o.bbox) add(v, 2);
  for (const double v : o.dimensions) add(v, 2);
  for (const double v : o.location) add(v, 2);
  add(o.rotation_y, 2);
  if (o.score) add(*o.score, 4);
  return line;
}

void write_file(const std::filesystem::path& path, const std::vector<Object>& objects) {
  std::ofstream out(path, std::ios::trunc);
  if (!out) throw std::runtime_error("cannot write label file " + path.string());
  for (const auto& object : objects) out << format_line(object) << '\n';
  if (!out) throw std::runtime_error("write failed for label file " + path.string());
}

}  // namespace cn3d::kitti
