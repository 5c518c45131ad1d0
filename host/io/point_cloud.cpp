#include "host/io/point_cloud.h"

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>

namespace cn3d {
namespace {

static_assert(std::endian::native == std::endian::little,
              "point files are little-endian float32; a big-endian host needs byte swapping");

[[noreturn]] void fail(const std::string& source, const std::string& why) {
  throw std::runtime_error("point file " + source + ": " + why);
}

void check_num_features(int num_features) {
  if (num_features < 3) throw std::invalid_argument("a point needs at least x, y, z");
}

// The size rules of a point file of `bytes` bytes, checked before anything is allocated.
void check_size(const std::string& source, uint64_t bytes, int num_features) {
  check_num_features(num_features);
  const uint64_t record_bytes = sizeof(float) * static_cast<uint64_t>(num_features);
  if (bytes == 0) fail(source, "is empty");
  if (bytes % record_bytes != 0)
    fail(source, "size " + std::to_string(bytes) + " bytes is not a multiple of the " +
                     std::to_string(record_bytes) + "-byte point record (" +
                     std::to_string(num_features) + " float32 values)");
  if (bytes / record_bytes > kMaxPointsPerFile)
    fail(source, "holds " + std::to_string(bytes / record_bytes) +
                     " points, more than the limit of " + std::to_string(kMaxPointsPerFile));
}

}  // namespace

PointCloud make_point_cloud(std::span<const float> values, int num_features) {
  check_num_features(num_features);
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
  const std::string source = path.string();
  std::error_code error;
  const auto status = std::filesystem::status(path, error);
  if (error || !std::filesystem::exists(status)) fail(source, "no such file");
  if (std::filesystem::is_directory(status)) fail(source, "is a directory, not a point file");
  if (!std::filesystem::is_regular_file(status)) fail(source, "is not a regular file");
  const auto bytes = std::filesystem::file_size(path, error);
  if (error) fail(source, "cannot read its size: " + error.message());
  check_size(source, bytes, num_features);

  std::vector<float> raw(bytes / sizeof(float));
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(source, "cannot be opened");
  in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(bytes));
  if (in.gcount() != static_cast<std::streamsize>(bytes)) fail(source, "short read");
  return make_point_cloud(raw, num_features);
}

PointCloud parse_point_data(std::span<const std::byte> data, int num_features,
                            const std::string& source) {
  check_size(source, data.size(), num_features);
  std::vector<float> raw(data.size() / sizeof(float));
  std::memcpy(raw.data(), data.data(), data.size());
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
