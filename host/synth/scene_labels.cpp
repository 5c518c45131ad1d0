#include "host/synth/scene_labels.h"

#include <algorithm>

#include "host/decode/boxes.h"
#include "host/kitti/export.h"

namespace cn3d {

kitti::Calib synthetic_calib() {
  kitti::Calib calib;
  // A KITTI-like left colour camera: focal length 721.5 px, principal point near the centre.
  calib.P2 << 721.5377, 0.0, 609.5593, 44.85728,  //
      0.0, 721.5377, 172.854, 0.2163791,          //
      0.0, 0.0, 1.0, 0.002745884;
  calib.R0_rect = Eigen::Matrix3d::Identity();
  // LiDAR (x forward, y left, z up) to camera (x right, y down, z forward).
  calib.Tr_velo_to_cam << 0.0, -1.0, 0.0, 0.0,  //
      0.0, 0.0, -1.0, -0.08,                    //
      1.0, 0.0, 0.0, -0.27;
  return calib;
}

std::vector<kitti::Object> scene_labels(const std::vector<SceneObject>& objects,
                                        const kitti::Calib& calib, kitti::ImageSize image) {
  std::vector<kitti::Object> labels;
  for (const SceneObject& object : objects) {
    const Box box{0,        1.0f,     object.x,   object.y, object.z, object.l,
                  object.w, object.h, object.yaw, false,    {}};
    const auto full = kitti::image_box(box, calib, image, /*clip=*/false);
    const auto clipped = kitti::image_box(box, calib, image, /*clip=*/true);
    if (!full || !clipped) continue;
    const double full_area = ((*full)[2] - (*full)[0]) * ((*full)[3] - (*full)[1]);
    const double visible_area =
        std::max(0.0, (*clipped)[2] - (*clipped)[0]) * std::max(0.0, (*clipped)[3] - (*clipped)[1]);
    if ((*full)[0] >= image.width || (*full)[1] >= image.height || (*full)[2] <= 0 ||
        (*full)[3] <= 0 || visible_area <= 0.0)
      continue;
    kitti::Object label = kitti::to_kitti_object(box, calib, image, object.type);
    label.score.reset();
    label.occluded = 0;
    label.truncated = full_area > 0.0
                          ? static_cast<float>(std::clamp(1.0 - visible_area / full_area, 0.0, 1.0))
                          : 0.0f;
    labels.push_back(label);
  }
  return labels;
}

}  // namespace cn3d
