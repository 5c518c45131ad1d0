// KITTI calibration files (calib/NNNNNN.txt of the object benchmark): the left color camera's
// projection P2, the rectifying rotation R0_rect and the LiDAR-to-camera transform
// Tr_velo_to_cam, with the frame conversions the exporter needs. Also the per-frame image sizes
// (image_sizes.txt beside the frames), which the 2D boxes are clipped to.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>

namespace cn3d::kitti {

struct Calib {
  Eigen::Matrix<double, 3, 4> P2 = Eigen::Matrix<double, 3, 4>::Zero();
  Eigen::Matrix3d R0_rect = Eigen::Matrix3d::Identity();
  Eigen::Matrix<double, 3, 4> Tr_velo_to_cam = Eigen::Matrix<double, 3, 4>::Zero();

  // LiDAR point to the rectified camera frame: R0_rect · Tr_velo_to_cam · (p, 1).
  Eigen::Vector3d lidar_to_rect(const Eigen::Vector3d& lidar) const;
  // The inverse (of the 4x4 form of that transform).
  Eigen::Vector3d rect_to_lidar(const Eigen::Vector3d& rect) const;
  // P2 · (p, 1) of a rectified-camera point: (u, v) pixels and the depth it divided by.
  Eigen::Vector3d project(const Eigen::Vector3d& rect) const;
};

// Parses the text of a calib file: lines "KEY: v1 v2 ..."; P2 and Tr_velo_to_cam need 12
// values, R0_rect 9; other keys (P0, P1, P3, Tr_imu_to_velo) are ignored. A missing or repeated
// key, a wrong value count, a non-number, a non-finite value or one over 1e12 in magnitude (it
// would overflow the transforms), a singular transform: std::runtime_error naming
// `where` (the file) and the key.
Calib parse_calib(std::string_view text, const std::string& where);
// Reads and parses a calib file; a file that cannot be opened: std::runtime_error naming it.
Calib read_calib(const std::filesystem::path& path);
// The text of a calib file with P2, R0_rect and Tr_velo_to_cam (P0, P1, P3 as copies of P2 and
// Tr_imu_to_velo as identity, so tools that expect every key find one); parse_calib reads it
// back exactly (values written with 17 significant digits).
std::string format_calib(const Calib& calib);
void write_calib(const std::filesystem::path& path, const Calib& calib);

struct ImageSize {
  int width = 0;
  int height = 0;
};

// image_sizes.txt: one "frame_id width height" line per frame. Malformed lines:
// std::runtime_error naming file and line.
std::map<std::string, ImageSize> read_image_sizes(const std::filesystem::path& path);

}  // namespace cn3d::kitti
