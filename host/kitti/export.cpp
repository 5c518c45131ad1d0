#include "host/kitti/export.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace cn3d::kitti {
namespace {

constexpr double kHalfPi = std::numbers::pi / 2.0;
// Depth of the near plane the box edges are clipped to before projection (the KITTI devkit
// drops boxes with a corner closer than this; clipping keeps the visible part).
constexpr double kNearPlane = 0.1;

// The 12 edges of the box as corner pairs (lidar_corners order: 0-3 bottom, 4-7 top).
constexpr int kEdges[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                               {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};

}  // namespace

std::array<Eigen::Vector3d, 8> lidar_corners(const Box& box) {
  const auto bev = bev_corners(box);
  const double bottom = static_cast<double>(box.z) - 0.5 * box.h;
  const double top = static_cast<double>(box.z) + 0.5 * box.h;
  std::array<Eigen::Vector3d, 8> corners;
  for (size_t i = 0; i < 4; ++i) {
    corners[i] = {bev[i][0], bev[i][1], bottom};
    corners[i + 4] = {bev[i][0], bev[i][1], top};
  }
  return corners;
}

std::optional<std::array<double, 4>> image_box(const Box& box, const Calib& calib, ImageSize image,
                                               bool clip) {
  std::array<Eigen::Vector3d, 8> rect;
  const auto corners = lidar_corners(box);
  for (size_t i = 0; i < 8; ++i) rect[i] = calib.lidar_to_rect(corners[i]);

  double left = std::numeric_limits<double>::infinity(), top = left;
  double right = -left, bottom = -left;
  bool any = false;
  auto add = [&](const Eigen::Vector3d& point) {
    const Eigen::Vector3d pixel = calib.project(point);
    left = std::min(left, pixel[0]);
    right = std::max(right, pixel[0]);
    top = std::min(top, pixel[1]);
    bottom = std::max(bottom, pixel[1]);
    any = true;
  };
  for (const auto& corner : rect)
    if (corner.z() >= kNearPlane) add(corner);
  for (const auto& edge : kEdges) {
    const Eigen::Vector3d& a = rect[static_cast<size_t>(edge[0])];
    const Eigen::Vector3d& b = rect[static_cast<size_t>(edge[1])];
    if ((a.z() < kNearPlane) != (b.z() < kNearPlane)) {
      const double t = (kNearPlane - a.z()) / (b.z() - a.z());
      add(a + t * (b - a));
    }
  }
  if (!any) return std::nullopt;
  if (clip) {
    const double max_u = image.width - 1, max_v = image.height - 1;
    left = std::clamp(left, 0.0, max_u);
    right = std::clamp(right, 0.0, max_u);
    top = std::clamp(top, 0.0, max_v);
    bottom = std::clamp(bottom, 0.0, max_v);
  }
  return std::array<double, 4>{left, top, right, bottom};
}

bool in_image(const Eigen::Vector3d& lidar, const Calib& calib, ImageSize image) {
  const Eigen::Vector3d rect = calib.lidar_to_rect(lidar);
  if (!(rect.z() > 0.0)) return false;
  const Eigen::Vector3d pixel = calib.project(rect);
  return pixel[0] >= 0.0 && pixel[0] < image.width && pixel[1] >= 0.0 && pixel[1] < image.height;
}

PointCloud crop_to_image(const PointCloud& cloud, const Calib& calib, ImageSize image) {
  PointCloud cropped;
  cropped.num_features = cloud.num_features;
  for (size_t i = 0; i < cloud.size(); ++i) {
    const auto point = cloud.point(i);
    if (in_image({point[0], point[1], point[2]}, calib, image))
      cropped.values.insert(cropped.values.end(), point.begin(), point.end());
  }
  return cropped;
}

Object to_kitti_object(const Box& box, const Calib& calib, ImageSize image,
                       const std::string& type) {
  Object object;
  object.type = type;
  object.truncated = -1.0;
  object.occluded = -1;
  const Eigen::Vector3d bottom_center(box.x, box.y, static_cast<double>(box.z) - 0.5 * box.h);
  const Eigen::Vector3d location = calib.lidar_to_rect(bottom_center);
  // Rounded to float like the box itself (single precision throughout the detector), so the
  // written result files do not depend on the label type's double precision.
  for (int i = 0; i < 3; ++i)
    object.location[static_cast<size_t>(i)] = static_cast<float>(location[i]);
  object.dimensions = {box.h, box.w, box.l};
  const double rotation_y = wrap_angle(-static_cast<double>(box.yaw) - kHalfPi);
  object.rotation_y = wrap_angle_float(rotation_y);
  object.alpha = wrap_angle_float(-std::atan2(-static_cast<double>(box.y), box.x) + rotation_y);
  if (const auto bbox = image_box(box, calib, image, true))
    for (size_t i = 0; i < 4; ++i) object.bbox[i] = static_cast<float>((*bbox)[i]);
  object.score = box.score;
  return object;
}

Box from_kitti_object(const Object& object, const Calib& calib, int cls) {
  Box box;
  box.cls = cls;
  box.score = static_cast<float>(object.score.value_or(1.0));
  const Eigen::Vector3d location(object.location[0], object.location[1], object.location[2]);
  const Eigen::Vector3d bottom_center = calib.rect_to_lidar(location);
  box.h = static_cast<float>(object.dimensions[0]);
  box.w = static_cast<float>(object.dimensions[1]);
  box.l = static_cast<float>(object.dimensions[2]);
  box.x = static_cast<float>(bottom_center.x());
  box.y = static_cast<float>(bottom_center.y());
  box.z = static_cast<float>(bottom_center.z() + 0.5 * box.h);
  box.yaw = wrap_angle_float(-static_cast<double>(object.rotation_y) - kHalfPi);
  return box;
}

std::vector<Object> export_boxes(std::span<const Box> boxes, const Calib& calib, ImageSize image,
                                 std::span<const std::string> class_names,
                                 const ExportOptions& options) {
  std::vector<Object> objects;
  for (const Box& box : boxes) {
    if (box.cls < 0 || static_cast<size_t>(box.cls) >= class_names.size())
      throw std::out_of_range("export_boxes: class id " + std::to_string(box.cls) +
                              " has no name (" + std::to_string(class_names.size()) +
                              " class names)");
    if (options.training_code_filters) {
      const auto bbox = image_box(box, calib, image, false);
      if (!bbox || (*bbox)[0] >= image.width || (*bbox)[1] >= image.height || (*bbox)[2] <= 0.0 ||
          (*bbox)[3] <= 0.0)
        continue;
      const double bottom = static_cast<double>(box.z) - 0.5 * box.h;
      const auto& r = options.range;
      if (!(box.x > r[0] && box.x < r[3] && box.y > r[1] && box.y < r[4] && bottom > r[2] &&
            bottom < r[5]))
        continue;
    }
    objects.push_back(
        to_kitti_object(box, calib, image, class_names[static_cast<size_t>(box.cls)]));
  }
  return objects;
}

}  // namespace cn3d::kitti
