// One detection through the installed C++ package: detect_one MODEL POINTS.bin
// Prints the device, one line per box and the stage timings; exit 1 with the message on error.
#include <centernet3d/centernet3d.h>

#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: detect_one MODEL POINTS.bin\n");
    return 2;
  }
  try {
    centernet3d::Detector detector(argv[1]);
    const auto points = centernet3d::read_point_file(argv[2], detector.num_point_features());
    const auto result = detector.detect(points, detector.num_point_features());
    std::printf("device: %s\npoints: %zu in, %zu kept, %d voxels\nboxes: %zu\n",
                detector.device().c_str(), result.points_in, result.points_kept, result.num_voxels,
                result.boxes.size());
    for (const auto& box : result.boxes)
      std::printf("%s %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", box.class_name.c_str(),
                  static_cast<double>(box.score), static_cast<double>(box.x),
                  static_cast<double>(box.y), static_cast<double>(box.z),
                  static_cast<double>(box.l), static_cast<double>(box.w),
                  static_cast<double>(box.h), static_cast<double>(box.yaw));
    for (const auto& [stage, ms] : result.timing_ms)
      std::printf("%s: %.1f ms\n", stage.c_str(), ms);
  } catch (const std::exception& error) {
    std::fprintf(stderr, "detect_one: %s\n", error.what());
    return 1;
  }
}
