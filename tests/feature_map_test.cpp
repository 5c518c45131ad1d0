// The CHW8 layout of dense feature maps and its planar conversions.
#include <gtest/gtest.h>

#include <numeric>

#include "host/ops/feature_map.h"

namespace cn3d {
namespace {

TEST(FeatureMap, BlockedIndexAndPadding) {
  const FeatureMapShape shape{11, 3, 5};  // 11 channels: two blocks, 5 padding channels
  EXPECT_EQ(shape.channel_blocks(), 2);
  EXPECT_EQ(shape.padded_size(), 16u * 3 * 5);
  EXPECT_EQ(shape.index(0, 0, 0), 0u);
  EXPECT_EQ(shape.index(7, 0, 0), 7u);
  EXPECT_EQ(shape.index(0, 0, 1), 8u);
  EXPECT_EQ(shape.index(8, 0, 0), 8u * 3 * 5);
  EXPECT_EQ(shape.index(10, 2, 4), ((1u * 3 + 2) * 5 + 4) * 8 + 2);
}

TEST(FeatureMap, PlanarRoundTripWithZeroPadding) {
  const FeatureMapShape shape{11, 3, 5};
  std::vector<float> planar(11 * 3 * 5);
  std::iota(planar.begin(), planar.end(), 1.0f);
  const auto blocked = planar_to_blocked(planar, shape);
  EXPECT_EQ(blocked[shape.index(4, 1, 2)], planar[4 * 15 + 1 * 5 + 2]);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 5; ++x)
      for (int lane = 3; lane < 8; ++lane)  // channels 11..15 are padding
        EXPECT_EQ(blocked[((1u * 3 + y) * 5 + x) * 8 + lane], 0.0f);
  EXPECT_EQ(blocked_to_planar(blocked, shape), planar);
  EXPECT_THROW(planar_to_blocked(std::vector<float>(3), shape), std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
