// The point-file reader (parse_point_data: the size rules and decoding read_point_file applies
// after reading). Input: one byte choosing the features per point (0..7, so the invalid counts
// below 3 are covered too), then the file's bytes.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>

#include "host/io/point_cloud.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using cn3d::fuzz::check;
  if (size < 1) return 0;
  const int num_features = data[0] % 8;
  const auto bytes = std::as_bytes(std::span(data + 1, size - 1));
  try {
    const cn3d::PointCloud cloud = cn3d::parse_point_data(bytes, num_features, "fuzz input");
    const size_t record = sizeof(float) * static_cast<size_t>(num_features);
    check(num_features >= 3, "a cloud with fewer than 3 features per point was accepted");
    check(cloud.num_features == num_features, "feature count changed");
    check(bytes.size() % record == 0, "a partial record was accepted");
    check(cloud.values.size() % static_cast<size_t>(num_features) == 0, "partial point kept");
    check(cloud.size() + cloud.non_finite_dropped == bytes.size() / record,
          "kept + dropped points differ from the records in the file");
    for (const float v : cloud.values) check(std::isfinite(v), "a non-finite value was kept");
  } catch (const std::invalid_argument&) {
    check(num_features < 3, "invalid_argument for a valid feature count");
  } catch (const std::runtime_error&) {
  }
  return 0;
}
