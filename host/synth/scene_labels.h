// Ground truth of the synthetic scene in KITTI's formats: a calibration like KITTI's (camera
// 0.27 m behind and 0.08 m below the LiDAR, looking along +x, a 1242 x 375 image) and label_2
// lines for the objects the camera sees, so `centernet3d detect --format kitti`, `--labels` and
// `eval` can run on a synthetic frame exactly as on a real one.
#pragma once

#include <vector>

#include "host/kitti/calib.h"
#include "host/kitti/label.h"
#include "host/synth/scene.h"

namespace cn3d {

kitti::Calib synthetic_calib();
inline constexpr kitti::ImageSize kSyntheticImageSize{1242, 375};

// One label per object whose projection reaches the image (others are outside the camera's
// view, as in KITTI's label_2): truncation = share of the projected 2D box outside the image,
// occlusion 0 (the scene does not trace occlusion between objects).
std::vector<kitti::Object> scene_labels(const std::vector<SceneObject>& objects,
                                        const kitti::Calib& calib, kitti::ImageSize image);

}  // namespace cn3d
