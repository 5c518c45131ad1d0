// The bird's-eye picture: geometry of points and boxes, and a valid PNG file.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "host/viz/bev_image.h"

namespace cn3d {
namespace {

BevImageOptions small_area() {
  BevImageOptions options;
  options.area = {0.0f, -5.0f, 10.0f, 5.0f};  // 10 m x 10 m
  options.metres_per_pixel = 0.1f;
  return options;
}

TEST(BevImage, PixelMappingPutsForwardUpAndLeftLeft) {
  const BevImage image(small_area());
  EXPECT_EQ(image.width(), 100);
  EXPECT_EQ(image.height(), 100);
  EXPECT_EQ(image.to_pixel(9.95f, 4.95f), (std::array<int, 2>{0, 0}));     // far left corner
  EXPECT_EQ(image.to_pixel(0.05f, -4.95f), (std::array<int, 2>{99, 99}));  // near right corner
}

TEST(BevImage, PointsAndBoxesAreDrawn) {
  BevImage image(small_area());
  image.draw_points(make_point_cloud(std::vector<float>{5.05f, 0.05f, 1.0f, 0.5f}, 4));
  const auto [pr, pc] = image.to_pixel(5.05f, 0.05f);
  EXPECT_EQ(image.pixel(pr, pc), (std::array<uint8_t, 3>{255, 255, 255}));  // z = 1 m: brightest

  // A 4 m x 2 m box heading along +y (yaw 90 deg) centred at (5, 0): its front edge is at y = 2.
  image.draw_box({5.0f, 0.0f, 4.0f, 2.0f, std::numbers::pi_v<float> / 2}, kPredictionColour, true);
  const auto front = image.to_pixel(5.0f, 1.99f);
  EXPECT_EQ(image.pixel(front[0], front[1]), kPredictionColour);
  const auto side = image.to_pixel(5.99f, 0.0f);  // long side at x = 6 m
  EXPECT_EQ(image.pixel(side[0], side[1]), kPredictionColour);
  const auto heading = image.to_pixel(5.0f, 1.0f);  // on the heading mark
  EXPECT_EQ(image.pixel(heading[0], heading[1]), kPredictionColour);
  const auto inside = image.to_pixel(5.5f, -1.0f);  // inside, off the mark
  EXPECT_EQ(image.pixel(inside[0], inside[1]), (std::array<uint8_t, 3>{0, 0, 0}));
}

TEST(BevImage, FarPointsAndWildBoxesDrawNothingAndAreDefined) {
  // Far away (finite floats past int range once in pixels) or NaN: pinned outside the image,
  // where the int conversions stay defined (UBSan runs this suite) and nothing is drawn.
  BevImage image(small_area());
  EXPECT_EQ(image.to_pixel(-1e30f, 0.0f)[0], 16'777'216);
  EXPECT_LT(image.to_pixel(std::nanf(""), 0.0f)[0], 0);
  image.draw_points(make_point_cloud(std::vector<float>{1e30f, -1e30f, 0.0f, 0.5f}, 4));
  image.draw_box({1e20f, 0.0f, 4.0f, 2.0f, 0.0f}, kGroundTruthColour, true);
  image.draw_box({5.0f, 0.0f, 1e25f, 2.0f, 0.3f}, kPredictionColour, true);
  image.draw_box({std::nanf(""), 0.0f, 4.0f, 2.0f, 0.0f}, kPredictionColour, true);
  for (int row = 0; row < image.height(); ++row)
    for (int col = 0; col < image.width(); ++col)
      ASSERT_EQ(image.pixel(row, col), (std::array<uint8_t, 3>{0, 0, 0})) << row << "," << col;
}

TEST(BevImage, WritesAPngWithTheRightSize) {
  BevImage image(small_area());
  image.draw_box({5.0f, 0.0f, 4.0f, 2.0f, 0.3f}, kGroundTruthColour, false);
  const auto path = std::filesystem::temp_directory_path() / "cn3d_bev_test.png";
  image.write_png(path);
  std::ifstream in(path, std::ios::binary);
  unsigned char header[24] = {};
  in.read(reinterpret_cast<char*>(header), sizeof header);
  EXPECT_EQ(header[1], 'P');
  EXPECT_EQ(header[2], 'N');
  EXPECT_EQ(header[3], 'G');
  EXPECT_EQ((header[16] << 24) | (header[17] << 16) | (header[18] << 8) | header[19], 100);
  EXPECT_EQ((header[20] << 24) | (header[21] << 16) | (header[22] << 8) | header[23], 100);
  std::filesystem::remove(path);
  EXPECT_THROW(image.write_png("/nonexistent-dir/x.png"), std::runtime_error);
}

}  // namespace
}  // namespace cn3d
