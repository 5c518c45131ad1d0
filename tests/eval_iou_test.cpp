// KITTI overlap measures: 2D box IoU, rotated bird's-eye-view IoU by convex clipping and 3D IoU,
// against areas and volumes computed by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "host/eval/iou.h"

namespace cn3d::eval {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(EvalImageIou, HandComputedCases) {
  const ImageBox a{0, 0, 10, 10};
  EXPECT_EQ(image_iou(a, a), 1.0);
  EXPECT_EQ(image_iou(a, {20, 20, 30, 30}), 0.0);                // disjoint
  EXPECT_EQ(image_iou(a, {10, 0, 20, 10}), 0.0);                 // touching edges
  EXPECT_EQ(image_iou(a, {10, 10, 20, 20}), 0.0);                // touching corners
  EXPECT_DOUBLE_EQ(image_iou(a, {5, 5, 15, 15}), 25.0 / 175.0);  // quarter overlap
  EXPECT_DOUBLE_EQ(image_iou(a, {5, 0, 15, 10}), 50.0 / 150.0);  // half overlap
  EXPECT_DOUBLE_EQ(image_iou(a, {2, 2, 6, 6}), 16.0 / 100.0);    // one inside the other
  EXPECT_DOUBLE_EQ(image_iou({2, 2, 6, 6}, a), 16.0 / 100.0);    // symmetric
  // Intersection over the first box's area (detection inside a DontCare region).
  EXPECT_EQ(image_overlap_of_first({2, 2, 6, 6}, a), 1.0);
  EXPECT_DOUBLE_EQ(image_overlap_of_first(a, {2, 2, 6, 6}), 0.16);
  EXPECT_DOUBLE_EQ(image_overlap_of_first(a, {3, 0, 13, 10}), 0.7);
}

Box3d box(double x, double z, double l, double w, double ry, double y = 1.0, double h = 1.5) {
  return Box3d{x, y, z, h, w, l, ry};
}

TEST(EvalConvexClip, PolygonsOfEitherOrientation) {
  const std::vector<Point2> square = {{0, 0}, {2, 0}, {2, 2}, {0, 2}};
  const std::vector<Point2> clockwise = {{1, 1}, {1, 3}, {3, 3}, {3, 1}};
  EXPECT_DOUBLE_EQ(convex_intersection_area(square, clockwise), 1.0);
  const std::vector<Point2> triangle = {{0, 0}, {4, 0}, {0, 4}};
  EXPECT_DOUBLE_EQ(convex_intersection_area(square, triangle), 4.0);  // square inside
  EXPECT_DOUBLE_EQ(convex_intersection_area(triangle, {{1, 1}, {5, 1}, {5, 5}, {1, 5}}), 2.0);
  EXPECT_EQ(convex_intersection_area(square, {{2, 0}, {4, 0}, {4, 2}, {2, 2}}), 0.0);  // touch
}

TEST(EvalBevIou, IdenticalDisjointAndTouching) {
  const Box3d a = box(3, 20, 4, 2, 0.3);
  EXPECT_NEAR(bev_iou(a, a), 1.0, 1e-12);
  EXPECT_EQ(bev_iou(a, box(30, 20, 4, 2, 0.3)), 0.0);
  // Two diamonds (squares turned by 45 degrees) whose axis-aligned bounds overlap but which do
  // not meet.
  const double side = std::sqrt(2.0);
  EXPECT_NEAR(bev_iou(box(0, 0, side, side, kPi / 4), box(1.9, 1.9, side, side, kPi / 4)), 0.0,
              1e-12);
  // End to end along the length: touching, no overlap.
  EXPECT_EQ(bev_iou(box(0, 0, 4, 2, 0), box(4, 0, 4, 2, 0)), 0.0);
  EXPECT_NEAR(bev_iou(box(0, 0, 4, 2, 0.8), box(4 * std::cos(0.8), -4 * std::sin(0.8), 4, 2, 0.8)),
              0.0, 1e-12);
}

TEST(EvalBevIou, RotatedByNinetyDegrees) {
  // A 4 x 2 box and the same turned by 90 degrees share a 2 x 2 square: 4 / (8 + 8 - 4).
  EXPECT_NEAR(bev_iou(box(1, 10, 4, 2, 0), box(1, 10, 4, 2, kPi / 2)), 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(bev_iou(box(1, 10, 4, 2, 0.4), box(1, 10, 4, 2, 0.4 + kPi / 2)), 1.0 / 3.0, 1e-12);
  // Turned by 180 degrees the footprint is the same.
  EXPECT_NEAR(bev_iou(box(1, 10, 4, 2, 0.4), box(1, 10, 4, 2, 0.4 + kPi)), 1.0, 1e-12);
}

TEST(EvalBevIou, SquareAndItsFortyFiveDegreeTurnMeetInARegularOctagon) {
  // Apothem 1: the octagon's area is 8 tan(pi / 8) = 8 (sqrt 2 - 1).
  const double octagon = 8.0 * (std::sqrt(2.0) - 1.0);
  EXPECT_NEAR(bev_intersection(box(0, 0, 2, 2, 0), box(0, 0, 2, 2, kPi / 4)), octagon, 1e-12);
  EXPECT_NEAR(bev_iou(box(0, 0, 2, 2, 0), box(0, 0, 2, 2, kPi / 4)), octagon / (8.0 - octagon),
              1e-12);
}

TEST(EvalBevIou, PartialOverlapsFollowTheDevkitHeading) {
  // Length points along (cos ry, -sin ry) in (x, z): shifting a 4 x 2 box by 1 m along its length
  // leaves 3 x 2 of it, IoU 6 / 10; by 1 m across, 4 x 1, IoU 4 / 12.
  for (const double ry : {0.0, 0.7, -2.1}) {
    const double c = std::cos(ry), s = std::sin(ry);
    const Box3d a = box(2, 15, 4, 2, ry);
    EXPECT_NEAR(bev_iou(a, box(2 + c, 15 - s, 4, 2, ry)), 0.6, 1e-12) << ry;
    EXPECT_NEAR(bev_iou(a, box(2 + s, 15 + c, 4, 2, ry)), 1.0 / 3.0, 1e-12) << ry;
    EXPECT_NEAR(bev_intersection(a, box(2 + s, 15 + c, 4, 2, ry)), 4.0, 1e-12) << ry;
  }
}

TEST(EvalBevIou, OneInsideTheOther) {
  // A 2 x 1 box turned differently but wholly inside a 6 x 4 one: 2 / 24.
  EXPECT_NEAR(bev_iou(box(5, 5, 6, 4, 0.5), box(5, 5, 2, 1, 1.2)), 2.0 / 24.0, 1e-12);
  EXPECT_NEAR(bev_iou(box(5, 5, 2, 1, 1.2), box(5, 5, 6, 4, 0.5)), 2.0 / 24.0, 1e-12);
  // A degenerate (zero or negative size, as DontCare rows carry) box overlaps nothing.
  EXPECT_EQ(bev_iou(box(5, 5, 6, 4, 0.5), box(5, 5, 0, 1, 0)), 0.0);
  EXPECT_EQ(bev_iou(box(5, 5, 6, 4, 0.5), box(5, 5, -1, -1, 0)), 0.0);
}

TEST(EvalIou3d, HeightOverlapTimesFootprint) {
  const Box3d a{1, 1.5, 20, 1.5, 1.6, 3.9, 0.2};
  EXPECT_NEAR(iou_3d(a, a), 1.0, 1e-12);
  // Same footprint 4 x 2, heights [-2, 0] and [-1, 1] (y down, location the bottom): 8 / 24.
  EXPECT_NEAR(iou_3d({0, 0, 10, 2, 2, 4, 0.3}, {0, 1, 10, 2, 2, 4, 0.3}), 1.0 / 3.0, 1e-12);
  // Stacked, touching: heights [-2, 0] and [-4, -2].
  EXPECT_EQ(iou_3d({0, 0, 10, 2, 2, 4, 0.3}, {0, -2, 10, 2, 2, 4, 0.3}), 0.0);
  // Location is the bottom centre: a spans [0, 2], b [0, 1]; 8 / (16 + 8 - 8) = 0.5. Read as the
  // top the two would not meet, read as the centre they would share half a metre.
  EXPECT_NEAR(iou_3d({0, 2, 10, 2, 2, 4, 0}, {0, 1, 10, 1, 2, 4, 0}), 0.5, 1e-12);
  // Turned by 90 degrees at equal heights: as in the bird's-eye view.
  EXPECT_NEAR(iou_3d({1, 1, 10, 1.5, 2, 4, 0}, {1, 1, 10, 1.5, 2, 4, kPi / 2}), 1.0 / 3.0, 1e-12);
  // Wholly inside: a 2 x 1 x 1 box within a 6 x 4 x 3 one: 2 / 72.
  EXPECT_NEAR(iou_3d({5, 2, 5, 3, 4, 6, 0.5}, {5, 1.5, 5, 1, 1, 2, 1.2}), 2.0 / 72.0, 1e-12);
  // Disjoint in the footprint, or only in height.
  EXPECT_EQ(iou_3d({0, 0, 10, 2, 2, 4, 0}, {9, 0, 10, 2, 2, 4, 0}), 0.0);
  EXPECT_EQ(iou_3d({0, 0, 10, 2, 2, 4, 0}, {0, -5, 10, 2, 2, 4, 0}), 0.0);
  // Shifted 1 m along the length and 1 m in height: (3 x 2) x 1 of 16 each: 6 / 26.
  EXPECT_NEAR(iou_3d({0, 0, 10, 2, 2, 4, 0}, {1, 1, 10, 2, 2, 4, 0}), 6.0 / 26.0, 1e-12);
}

}  // namespace
}  // namespace cn3d::eval
