// A bird's-eye picture of a frame: points, predicted boxes with a heading mark, ground-truth
// boxes in another colour. Written as PNG (libpng). Image up = +x (forward), left = +y.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "host/io/point_cloud.h"

namespace cn3d {

// A box footprint in the runtime's convention (LiDAR frame, center, l along the heading,
// heading counter-clockwise from +x).
struct BevBox {
  float x, y, l, w, yaw;
};

struct BevImageOptions {
  // x_min, y_min, x_max, y_max in metres: the area drawn.
  std::array<float, 4> area{0.0f, -40.0f, 70.4f, 40.0f};
  float metres_per_pixel = 0.1f;
};

class BevImage {
 public:
  explicit BevImage(const BevImageOptions& options);

  int width() const { return width_; }
  int height() const { return height_; }

  void draw_points(const PointCloud& cloud);
  // Outline in `rgb`; with `heading`, a line from the center to the front edge.
  void draw_box(const BevBox& box, std::array<uint8_t, 3> rgb, bool heading);
  std::array<uint8_t, 3> pixel(int row, int col) const;
  // Pixel (row, col) of a LiDAR point; may lie outside the image.
  std::array<int, 2> to_pixel(float x, float y) const;

  void write_png(const std::filesystem::path& path) const;

 private:
  void line(std::array<int, 2> a, std::array<int, 2> b, std::array<uint8_t, 3> rgb);
  void set(int row, int col, std::array<uint8_t, 3> rgb);

  BevImageOptions options_;
  int width_ = 0;
  int height_ = 0;
  std::vector<uint8_t> rgb_;
};

// Colours used by `centernet3d detect --bev`.
inline constexpr std::array<uint8_t, 3> kPredictionColour{60, 220, 60};
inline constexpr std::array<uint8_t, 3> kGroundTruthColour{230, 50, 50};

}  // namespace cn3d
