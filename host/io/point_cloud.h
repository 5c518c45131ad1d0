// Point clouds as the runtime sees them: N points of F float32 features each (x, y, z, then
// reflectance and, for multi-sweep clouds, the time lag), in file order.
#pragma once

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

namespace cn3d {

struct PointCloud {
  int num_features = 4;
  std::vector<float> values;      // N * num_features, point-major
  size_t non_finite_dropped = 0;  // points removed on load because a value was NaN or Inf

  size_t size() const { return num_features > 0 ? values.size() / num_features : 0; }
  bool empty() const { return values.empty(); }
  std::span<const float> point(size_t i) const {
    return {values.data() + i * num_features, static_cast<size_t>(num_features)};
  }
};

// A read-only view of N points of F features: a PointCloud's, or memory the caller owns (the
// Python binding passes a NumPy array's buffer this way, without a copy). Converts implicitly
// from a PointCloud, so code that takes a view takes a cloud too.
struct PointCloudView {
  std::span<const float> values;  // N * num_features, point-major
  int num_features = 4;

  PointCloudView() = default;
  PointCloudView(std::span<const float> point_values, int features)
      : values(point_values), num_features(features) {}
  PointCloudView(const PointCloud& cloud)  // NOLINT(google-explicit-constructor): by design
      : values(cloud.values), num_features(cloud.num_features) {}

  size_t size() const { return num_features > 0 ? values.size() / num_features : 0; }
};

// Limits that keep a hostile file from taking the machine down.
inline constexpr size_t kMaxPointsPerFile = 8'000'000;

// Reads a KITTI-style .bin file: little-endian float32 records of `num_features` values.
// Missing file, a directory, an empty file, a size that is not a whole number of records or
// more than kMaxPointsPerFile points: std::runtime_error naming the file. Points with any
// non-finite value are dropped and counted in non_finite_dropped.
PointCloud read_point_file(const std::filesystem::path& path, int num_features = 4);

// The same checks and decoding on a whole file's bytes already in memory (`source` names it in
// errors): read_point_file applies exactly these rules after reading. num_features < 3:
// std::invalid_argument.
PointCloud parse_point_data(std::span<const std::byte> data, int num_features,
                            const std::string& source);

// Writes the cloud in the same format (used by `centernet3d synth`).
void write_point_file(const std::filesystem::path& path, const PointCloud& cloud);

// Copies `values` (N * num_features) into a cloud, dropping and counting non-finite points.
PointCloud make_point_cloud(std::span<const float> values, int num_features);

}  // namespace cn3d
