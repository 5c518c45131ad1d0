#include "host/io/point_cloud.h"

#include <bit>
#include <cmath>
#include <fstream>
#include <stdexcept>
#include <string>

namespace cn3d {
namespace {

static_assert(std::endian::native == std::endian::little,
              "point files are little-endian float32; a big-endian host needs byte swapping");

[[noreturn]] void fail(const std::filesystem::path& path, const std::string& why) {
  throw std::runtime_error("point file " + path.string() + ": " + why);
}

}  // namespace

PointCloud make_point_cloud(std::span<const float> values, int num_features) {
  if (num_features < 3) throw std::invalid_argument("a point needs at least x, y, z");
  PointCloud cloud;
  cloud.num_features = num_features;
  cloud.values.reserve(values.size());
  const size_t n = values.size() / static_cast<size_t>(num_features);
  for (size_t i = 0; i < n; ++i) {
    const auto record = values.subspan(i * num_features, num_features);
    bool finite = true;
    for (float v : record) finite = finite && std::isfinite(v);
    if (!finite) {
      ++cloud.non_finite_dropped;
      continue;
    }
    cloud.values.insert(cloud.values.end(), record.begin(), record.end());
  }
  return cloud;
}

PointCloud read_point_file(const std::filesystem::path& path, int num_features) {
  std::error_code error;
  const auto status = std::filesystem::status(path, error);
  if (error || !std::filesystem::exists(status)) fail(path, "no such file");
  if (std::filesystem::is_directory(status)) fail(path, "is a directory, not a point file");
  if (!std::filesystem::is_regular_file(status)) fail(path, "is not a regular file");
  const auto bytes = std::filesystem::file_size(path, error);
  if (error) fail(path, "cannot read its size: " + error.message());
  const size_t record_bytes = sizeof(float) * static_cast<size_t>(num_features);
  if (bytes == 0) fail(path, "is empty");
  if (bytes % record_bytes != 0)
    fail(path, "size " + std::to_string(bytes) + " bytes is not a multiple of the " +
                   std::to_string(record_bytes) + "-byte point record (" +
                   std::to_string(num_features) + " float32 values)");
  if (bytes / record_bytes > kMaxPointsPerFile)
    fail(path, "holds " + std::to_string(bytes / record_bytes) +
                   " points, more than the limit of " + std::to_string(kMaxPointsPerFile));

  std::vector<float> raw(bytes / sizeof(float));
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot be opened");
  in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(bytes));
  if (in.gcount() != static_cast<std::streamsize>(bytes)) fail(path, "short read");
  return make_point_cloud(raw, num_features);
}

void write_point_file(const std::filesystem::path& path, const PointCloud& cloud) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error("cannot write point file " + path.string());
  out.write(reinterpret_cast<const char*>(cloud.values.data()),
            static_cast<std::streamsize>(cloud.values.size() * sizeof(float)));
  if (!out) throw std::runtime_error("write failed for point file " + path.string());
}

}  // namespace cn3d
