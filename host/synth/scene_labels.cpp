#include "host/synth/scene_labels.h"

#include <algorithm>

#include "host/decode/boxes.h"
#include "host/kitti/export.h"

namespace cn3d {

kitti::Calib synthetic_calib() {
  // KITTI's own calibration of its 2011_09_26 drives (that of most object-benchmark frames,
  // e.g. training/calib/000003.txt): the left colour camera 0.27 m ahead of and 0.08 m below the
  // LiDAR, pitched up by 0.85 degrees.
  kitti::Calib calib;
  calib.P2 << 721.5377, 0.0, 609.5593, 44.85728,  //
      0.0, 721.5377, 172.854, 0.2163791,          //
      0.0, 0.0, 1.0, 0.002745884;
  calib.R0_rect << 0.9999239, 0.00983776, -0.007445048,  //
      -0.009869795, 0.9999421, -0.004278459,             //
      0.007402527, 0.004351614, 0.9999631;
  calib.Tr_velo_to_cam << 0.007533745, -0.9999714, -0.000616602, -0.004069766,  //
      0.01480249, 0.0007280733, -0.9998902, -0.07631618,                        //
      0.9998621, 0.00752379, 0.01480755, -0.2717806;
  return calib;
}

Box to_box(const SceneObject& object) {
  return Box{0,        1.0f,     object.x,   object.y, object.z, object.l,
             object.w, object.h, object.yaw, false,    {}};
}

std::optional<double> image_share(const SceneObject& object, const kitti::Calib& calib,
                                  kitti::ImageSize image) {
  const Box box = to_box(object);
  const auto full = kitti::image_box(box, calib, image, /*clip=*/false);
  const auto clipped = kitti::image_box(box, calib, image, /*clip=*/true);
  if (!full || !clipped) return std::nullopt;
  const double full_area = ((*full)[2] - (*full)[0]) * ((*full)[3] - (*full)[1]);
  const double visible_area =
      std::max(0.0, (*clipped)[2] - (*clipped)[0]) * std::max(0.0, (*clipped)[3] - (*clipped)[1]);
  if ((*full)[0] >= image.width || (*full)[1] >= image.height || (*full)[2] <= 0 ||
      (*full)[3] <= 0 || visible_area <= 0.0)
    return std::nullopt;
  return full_area > 0.0 ? std::clamp(visible_area / full_area, 0.0, 1.0) : 1.0;
}

std::vector<kitti::Object> scene_labels(const std::vector<SceneObject>& objects,
                                        const kitti::Calib& calib, kitti::ImageSize image) {
  std::vector<kitti::Object> labels;
  for (const SceneObject& object : objects) {
    const auto share = image_share(object, calib, image);
    if (!share) continue;
    kitti::Object label = kitti::to_kitti_object(to_box(object), calib, image, object.type);
    label.score.reset();
    label.occluded = object.occluded;
    label.truncated = static_cast<float>(1.0 - *share);
    labels.push_back(label);
  }
  return labels;
}

}  // namespace cn3d
