// LiDAR-frame boxes (host/decode/boxes.h) to KITTI camera-frame objects and back (spec §5):
// bottom-center location R0_rect · Tr_velo_to_cam · (x, y, z − h/2, 1), dims h w l,
// rotation_y = −yaw − π/2 wrapped to [−π, π), alpha = −atan2(−y, x) + rotation_y wrapped to
// [−π, π), and the 2D box: the image-clipped projection of the 8 corners with P2. Also the crop
// of a cloud to the camera's image that makes KITTI's velodyne_reduced from velodyne.
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "host/decode/boxes.h"
#include "host/io/point_cloud.h"
#include "host/kitti/calib.h"
#include "host/kitti/label.h"

namespace cn3d::kitti {

// The 8 corners of a box in the LiDAR frame: the bev_corners() order at the bottom face, then
// the same at the top.
std::array<Eigen::Vector3d, 8> lidar_corners(const Box& box);

// The 2D box (left, top, right, bottom) of a box in the image: the bounds of its 8 projected
// corners, the box's edges first clipped to the plane 0.1 m in front of the camera so that
// corners behind it do not flip. `clip` limits it to [0, width − 1] x [0, height − 1] (KITTI's
// pixel convention). nullopt when no part of the box is in front of the camera.
std::optional<std::array<double, 4>> image_box(const Box& box, const Calib& calib, ImageSize image,
                                               bool clip = true);

// Whether a LiDAR point is seen by the camera as in KITTI's velodyne_reduced: positive depth in
// the rectified camera frame and a P2 projection with 0 <= u < width and 0 <= v < height.
bool in_image(const Eigen::Vector3d& lidar, const Calib& calib, ImageSize image);

// The points of a cloud that are in_image, in their order, every feature kept.
PointCloud crop_to_image(const PointCloud& cloud, const Calib& calib, ImageSize image);

// One detection as a KITTI object (truncated and occluded −1, as for result files; score set).
// The 2D box of a box wholly behind the camera is (0, 0, 0, 0).
Object to_kitti_object(const Box& box, const Calib& calib, ImageSize image,
                       const std::string& type);

// The inverse, for ground-truth labels: a LiDAR box of class `cls` with the label's score if any
// (else 1).
Box from_kitti_object(const Object& object, const Calib& calib, int cls = 0);

struct ExportOptions {
  // The training code's extra filters: drop a box whose unclipped 2D box misses the image
  // (left >= width, top >= height, right <= 0 or bottom <= 0) or whose LiDAR bottom center is
  // not strictly inside `range` (x_min, y_min, z_min, x_max, y_max, z_max).
  bool training_code_filters = false;
  std::array<float, 6> range{0.0f, -40.0f, -3.0f, 70.4f, 40.0f, 0.0f};
};

// Boxes to the objects of one frame's result file; class_names[box.cls] is the type (a class id
// without a name: std::out_of_range).
std::vector<Object> export_boxes(std::span<const Box> boxes, const Calib& calib, ImageSize image,
                                 std::span<const std::string> class_names,
                                 const ExportOptions& options = {});

}  // namespace cn3d::kitti
