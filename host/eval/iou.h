// Overlap measures of the KITTI object benchmark, all in double precision.
//
// Boxes are in the devkit's camera frame: x right, y down, z forward; `location` is the centre
// of the box's bottom face, dimensions are h (along y), w, l; rotation_y turns the box about the
// camera's y axis so that its length points along (cos ry, 0, -sin ry). The bird's-eye view is the
// x-z plane; the box occupies heights [y - h, y] (y points down).
#pragma once

#include <array>
#include <vector>

namespace cn3d::eval {

struct Point2 {
  double x = 0.0;
  double y = 0.0;
};

// Image box: left, top, right, bottom pixels.
struct ImageBox {
  double left = 0.0, top = 0.0, right = 0.0, bottom = 0.0;
};

struct Box3d {
  double x = 0.0, y = 0.0, z = 0.0;  // bottom centre, camera frame
  double h = 0.0, w = 0.0, l = 0.0;  // metres
  double ry = 0.0;                   // radians about the camera y axis
};

// Intersection over union of two image boxes; 0 when they do not overlap (or only touch).
double image_iou(const ImageBox& a, const ImageBox& b);

// Intersection area over the area of `a` alone: how much of a detection `a` lies inside a
// DontCare region `b` (the devkit's criterion 0).
double image_overlap_of_first(const ImageBox& a, const ImageBox& b);

// The four corners of the box's footprint in the (x, z) plane, counter-clockwise in that plane.
std::array<Point2, 4> bev_corners(const Box3d& box);

// Area of the intersection of two convex polygons given counter-clockwise, by clipping one
// against each edge of the other (Sutherland-Hodgman), exact up to double rounding.
double convex_intersection_area(const std::vector<Point2>& subject,
                                const std::vector<Point2>& clip);

// Intersection area of the two footprints in the bird's-eye view.
double bev_intersection(const Box3d& a, const Box3d& b);

// Rotated intersection over union in the bird's-eye view.
double bev_iou(const Box3d& a, const Box3d& b);

// 3D intersection over union: footprint intersection times the overlap of the height ranges.
double iou_3d(const Box3d& a, const Box3d& b);

}  // namespace cn3d::eval
