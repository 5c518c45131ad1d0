#include "host/kitti/calib.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <charconv>
#include <cmath>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace cn3d::kitti {
namespace {

// Whitespace-separated tokens of a line.
std::vector<std::string> tokens(std::string_view text) {
  std::istringstream in{std::string(text)};
  std::vector<std::string> out;
  for (std::string token; in >> token;) out.push_back(std::move(token));
  return out;
}

// Calibration values are pixels, metres and rotation entries: far below this. The bound keeps
// every product the transforms form (4x4 determinant and inverse, projection) finite.
constexpr double kMaxCalibValue = 1e12;

std::optional<double> to_double(std::string_view text) {
  double value = 0.0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size() || !std::isfinite(value))
    return std::nullopt;
  return value;
}

Eigen::Matrix4d velo_to_rect(const Calib& calib) {
  Eigen::Matrix4d tr = Eigen::Matrix4d::Identity();
  tr.topRows<3>() = calib.Tr_velo_to_cam;
  Eigen::Matrix4d r0 = Eigen::Matrix4d::Identity();
  r0.topLeftCorner<3, 3>() = calib.R0_rect;
  return r0 * tr;
}

}  // namespace

Eigen::Vector3d Calib::lidar_to_rect(const Eigen::Vector3d& lidar) const {
  return R0_rect * (Tr_velo_to_cam.leftCols<3>() * lidar + Tr_velo_to_cam.col(3));
}

Eigen::Vector3d Calib::rect_to_lidar(const Eigen::Vector3d& rect) const {
  const Eigen::Vector4d lidar = velo_to_rect(*this).inverse() * rect.homogeneous();
  return lidar.head<3>() / lidar[3];
}

Eigen::Vector3d Calib::project(const Eigen::Vector3d& rect) const {
  const Eigen::Vector3d image = P2 * rect.homogeneous();
  return {image[0] / image[2], image[1] / image[2], image[2]};
}

Calib parse_calib(std::string_view text, const std::string& where) {
  std::map<std::string, std::vector<double>, std::less<>> values;
  size_t line_start = 0;
  for (int number = 1; line_start <= text.size(); ++number) {
    size_t line_end = text.find('\n', line_start);
    if (line_end == std::string_view::npos) line_end = text.size();
    const std::string_view line = text.substr(line_start, line_end - line_start);
    line_start = line_end + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    const size_t colon = line.find(':');
    if (colon == std::string_view::npos)
      throw std::runtime_error(where + ":" + std::to_string(number) +
                               ": expected 'KEY: values', got '" + std::string(line) + "'");
    const auto key_fields = tokens(line.substr(0, colon));
    if (key_fields.size() != 1)
      throw std::runtime_error(where + ":" + std::to_string(number) + ": malformed key '" +
                               std::string(line.substr(0, colon)) + "'");
    const std::string key(key_fields[0]);
    if (key != "P2" && key != "R0_rect" && key != "Tr_velo_to_cam") continue;
    if (values.count(key)) throw std::runtime_error(where + ": key '" + key + "' appears twice");
    std::vector<double> parsed;
    const auto fields = tokens(line.substr(colon + 1));
    for (size_t i = 0; i < fields.size(); ++i) {
      const auto value = to_double(fields[i]);
      if (!value)
        throw std::runtime_error(where + ": key '" + key + "' value " + std::to_string(i + 1) +
                                 " is not a finite number: '" + fields[i] + "'");
      if (std::abs(*value) > kMaxCalibValue)
        throw std::runtime_error(where + ": key '" + key + "' value " + std::to_string(i + 1) +
                                 " is out of range (magnitude over 1e12): '" + fields[i] + "'");
      parsed.push_back(*value);
    }
    values.emplace(key, std::move(parsed));
  }

  auto take = [&](const char* key, size_t expected) -> const std::vector<double>& {
    const auto it = values.find(key);
    if (it == values.end()) throw std::runtime_error(where + ": missing key '" + key + "'");
    if (it->second.size() != expected)
      throw std::runtime_error(where + ": key '" + key + "' has " +
                               std::to_string(it->second.size()) + " values, expected " +
                               std::to_string(expected));
    return it->second;
  };
  Calib calib;
  const auto& p2 = take("P2", 12);
  const auto& r0 = take("R0_rect", 9);
  const auto& tr = take("Tr_velo_to_cam", 12);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      calib.P2(r, c) = p2[static_cast<size_t>(r * 4 + c)];
      calib.Tr_velo_to_cam(r, c) = tr[static_cast<size_t>(r * 4 + c)];
    }
    for (int c = 0; c < 3; ++c) calib.R0_rect(r, c) = r0[static_cast<size_t>(r * 3 + c)];
  }
  const Eigen::Matrix4d transform = velo_to_rect(calib);
  if (std::abs(transform.determinant()) < 1e-9)
    throw std::runtime_error(where + ": R0_rect · Tr_velo_to_cam is singular");
  // Relative too: with entries near 1e9 a singular transform's determinant rounds to far more
  // than 1e-9, and its inverse is not finite (found by calib_fuzz). A real calib's condition
  // number is below 1e3; the largest values allowed (1e12) give ~2e12.
  const Eigen::JacobiSVD<Eigen::Matrix4d> svd(transform);
  const Eigen::Vector4d sigma = svd.singularValues();
  if (!(sigma[3] > 1e-15 * sigma[0]))
    throw std::runtime_error(where + ": R0_rect · Tr_velo_to_cam is singular (condition number " +
                             std::to_string(sigma[0] / sigma[3]) + ")");
  return calib;
}

Calib read_calib(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("calib file " + path.string() + ": cannot be opened");
  std::ostringstream text;
  text << in.rdbuf();
  return parse_calib(text.str(), "calib file " + path.string());
}

std::map<std::string, ImageSize> read_image_sizes(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("image size file " + path.string() + ": cannot be opened");
  std::map<std::string, ImageSize> sizes;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const auto fields = tokens(line);
    if (fields.empty()) continue;
    const std::string where = path.string() + ":" + std::to_string(number);
    if (fields.size() != 3) throw std::runtime_error(where + ": expected 'frame_id width height'");
    ImageSize size;
    int* targets[] = {&size.width, &size.height};
    for (int i = 0; i < 2; ++i) {
      const std::string& field = fields[static_cast<size_t>(i) + 1];
      const auto [end, error] =
          std::from_chars(field.data(), field.data() + field.size(), *targets[i]);
      if (error != std::errc() || end != field.data() + field.size() || *targets[i] <= 0)
        throw std::runtime_error(where + ": image size is not a positive integer: '" + field + "'");
    }
    sizes[fields[0]] = size;
  }
  return sizes;
}

namespace {

template <typename Matrix>
std::string calib_line(const char* key, const Matrix& m) {
  std::ostringstream out;
  out.precision(17);
  out << key << ":";
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out << ' ' << m(r, c);
  out << '\n';
  return out.str();
}

}  // namespace

std::string format_calib(const Calib& calib) {
  Eigen::Matrix<double, 3, 4> imu_to_velo = Eigen::Matrix<double, 3, 4>::Zero();
  imu_to_velo.leftCols<3>().setIdentity();
  return calib_line("P0", calib.P2) + calib_line("P1", calib.P2) + calib_line("P2", calib.P2) +
         calib_line("P3", calib.P2) + calib_line("R0_rect", calib.R0_rect) +
         calib_line("Tr_velo_to_cam", calib.Tr_velo_to_cam) +
         calib_line("Tr_imu_to_velo", imu_to_velo);
}

void write_calib(const std::filesystem::path& path, const Calib& calib) {
  std::ofstream out(path, std::ios::trunc);
  out << format_calib(calib);
  if (!out) throw std::runtime_error("cannot write calib file " + path.string());
}

}  // namespace cn3d::kitti
