#include "host/eval/iou.h"

#include <algorithm>
#include <cmath>

namespace cn3d::eval {
namespace {

double cross(const Point2& o, const Point2& a, const Point2& b) {
  return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
}

double signed_area(const std::vector<Point2>& polygon) {
  double twice = 0.0;
  for (size_t i = 0; i < polygon.size(); ++i) {
    const Point2& p = polygon[i];
    const Point2& q = polygon[(i + 1) % polygon.size()];
    twice += p.x * q.y - q.x * p.y;
  }
  return 0.5 * twice;
}

std::vector<Point2> counter_clockwise(std::vector<Point2> polygon) {
  if (signed_area(polygon) < 0.0) std::reverse(polygon.begin(), polygon.end());
  return polygon;
}

bool has_volume(const Box3d& box) { return box.h > 0.0 && box.w > 0.0 && box.l > 0.0; }

double image_intersection(const ImageBox& a, const ImageBox& b) {
  const double w = std::min(a.right, b.right) - std::max(a.left, b.left);
  const double h = std::min(a.bottom, b.bottom) - std::max(a.top, b.top);
  if (w <= 0.0 || h <= 0.0) return 0.0;
  return w * h;
}

double image_area(const ImageBox& box) { return (box.right - box.left) * (box.bottom - box.top); }

}  // namespace

double image_iou(const ImageBox& a, const ImageBox& b) {
  const double inter = image_intersection(a, b);
  if (inter <= 0.0) return 0.0;
  return inter / (image_area(a) + image_area(b) - inter);
}

double image_overlap_of_first(const ImageBox& a, const ImageBox& b) {
  const double inter = image_intersection(a, b);
  if (inter <= 0.0) return 0.0;
  return inter / image_area(a);
}

std::array<Point2, 4> bev_corners(const Box3d& box) {
  const double c = std::cos(box.ry);
  const double s = std::sin(box.ry);
  // Footprint offsets (along the length, along the width), counter-clockwise in (x, z).
  const double u[4] = {box.l / 2, -box.l / 2, -box.l / 2, box.l / 2};
  const double v[4] = {box.w / 2, box.w / 2, -box.w / 2, -box.w / 2};
  std::array<Point2, 4> corners;
  for (int i = 0; i < 4; ++i)
    corners[static_cast<size_t>(i)] = {box.x + c * u[i] + s * v[i], box.z - s * u[i] + c * v[i]};
  return corners;
}

double convex_intersection_area(const std::vector<Point2>& subject,
                                const std::vector<Point2>& clip) {
  if (subject.size() < 3 || clip.size() < 3) return 0.0;
  std::vector<Point2> polygon = counter_clockwise(subject);
  const std::vector<Point2> edges = counter_clockwise(clip);
  std::vector<Point2> next;
  for (size_t e = 0; e < edges.size() && !polygon.empty(); ++e) {
    const Point2& a = edges[e];
    const Point2& b = edges[(e + 1) % edges.size()];
    next.clear();
    for (size_t i = 0; i < polygon.size(); ++i) {
      const Point2& p = polygon[i];
      const Point2& q = polygon[(i + 1) % polygon.size()];
      // Signed distances (times |ab|) to the clip line; >= 0 is inside (on the left).
      const double dp = cross(a, b, p);
      const double dq = cross(a, b, q);
      if (dp >= 0.0) next.push_back(p);
      // The edge p-q crosses the line: one end strictly outside, so dp != dq.
      if ((dp >= 0.0) != (dq >= 0.0)) {
        const double t = dp / (dp - dq);
        next.push_back({p.x + t * (q.x - p.x), p.y + t * (q.y - p.y)});
      }
    }
    polygon.swap(next);
  }
  if (polygon.size() < 3) return 0.0;
  return std::max(0.0, signed_area(polygon));
}

double bev_intersection(const Box3d& a, const Box3d& b) {
  if (!has_volume(a) || !has_volume(b)) return 0.0;
  const auto ca = bev_corners(a);
  const auto cb = bev_corners(b);
  return convex_intersection_area({ca.begin(), ca.end()}, {cb.begin(), cb.end()});
}

double bev_iou(const Box3d& a, const Box3d& b) {
  const double inter = bev_intersection(a, b);
  if (inter <= 0.0) return 0.0;
  return inter / (a.l * a.w + b.l * b.w - inter);
}

double iou_3d(const Box3d& a, const Box3d& b) {
  const double area = bev_intersection(a, b);
  if (area <= 0.0) return 0.0;
  // y points down: a box spans [y - h, y].
  const double overlap = std::min(a.y, b.y) - std::max(a.y - a.h, b.y - b.h);
  if (overlap <= 0.0) return 0.0;
  const double inter = area * overlap;
  return inter / (a.l * a.w * a.h + b.l * b.w * b.h - inter);
}

}  // namespace cn3d::eval
