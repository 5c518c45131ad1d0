// The KITTI calib parser (parse_calib, which read_calib calls on the file's text). An accepted
// calib must be usable: a finite, invertible LiDAR-to-camera transform, and format_calib's text
// must parse back to exactly the same matrices.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string_view>

#include "host/kitti/calib.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using cn3d::fuzz::check;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  cn3d::kitti::Calib calib;
  try {
    calib = cn3d::kitti::parse_calib(text, "fuzz input");
  } catch (const std::runtime_error&) {
    return 0;
  }
  check(calib.P2.allFinite() && calib.R0_rect.allFinite() && calib.Tr_velo_to_cam.allFinite(),
        "non-finite calib values accepted");
  const Eigen::Vector3d point(10.0, -2.0, 0.5);
  const Eigen::Vector3d back = calib.rect_to_lidar(calib.lidar_to_rect(point));
  check(back.allFinite(), "an accepted calib maps a LiDAR point to a non-finite one and back");
  const cn3d::kitti::Calib again =
      cn3d::kitti::parse_calib(cn3d::kitti::format_calib(calib), "round trip");
  check(again.P2 == calib.P2 && again.R0_rect == calib.R0_rect &&
            again.Tr_velo_to_cam == calib.Tr_velo_to_cam,
        "format_calib does not read back exactly");
  return 0;
}
