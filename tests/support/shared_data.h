// Where the shared KITTI frames live, and a skip for when they are absent (KITTI's licence keeps
// them out of the repository).
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

namespace cn3d::test {

// $CN3D_SHARED_DIR, else the ../shared beside the source tree (compiled in by CMake).
inline std::filesystem::path shared_dir() {
  if (const char* env = std::getenv("CN3D_SHARED_DIR")) return env;
  return CN3D_DEFAULT_SHARED_DIR;
}

inline std::filesystem::path kitti_dir() { return shared_dir() / "data" / "kitti" / "training"; }

// The sorted frame ids ("000000", ...) present under velodyne_reduced/, or empty if absent.
inline std::vector<std::string> kitti_frames() {
  std::vector<std::string> ids;
  const auto dir = kitti_dir() / "velodyne_reduced";
  std::error_code error;
  if (!std::filesystem::is_directory(dir, error)) return ids;
  for (const auto& entry : std::filesystem::directory_iterator(dir))
    if (entry.path().extension() == ".bin") ids.push_back(entry.path().stem().string());
  std::sort(ids.begin(), ids.end());
  return ids;
}

}  // namespace cn3d::test

// Skips the current test with a message naming the missing folder.
#define CN3D_REQUIRE_KITTI()                                                          \
  do {                                                                                \
    if (::cn3d::test::kitti_frames().empty())                                         \
      GTEST_SKIP() << "KITTI frames not found under " << ::cn3d::test::kitti_dir()    \
                   << " (../shared is absent); set CN3D_SHARED_DIR to run this test"; \
  } while (0)
