// Ground truth of the synthetic scene in KITTI's formats: KITTI's calibration of its 2011_09_26
// drives (camera 0.27 m ahead of and 0.08 m below the LiDAR, a 1242 x 375 image) and label_2
// lines for the objects the camera sees, so `centernet3d detect --format kitti`, `--labels` and
// `eval` can run on a synthetic frame exactly as on a real one.
#pragma once

#include <optional>
#include <vector>

#include "host/decode/boxes.h"
#include "host/kitti/calib.h"
#include "host/kitti/label.h"
#include "host/synth/scene.h"

namespace cn3d {

kitti::Calib synthetic_calib();
inline constexpr kitti::ImageSize kSyntheticImageSize{1242, 375};

// The object as a runtime box (class 0, score 1).
Box to_box(const SceneObject& object);

// The share of the object's projected 2D box inside the image; nullopt when the projection
// misses the image (or lies behind the camera).
std::optional<double> image_share(const SceneObject& object, const kitti::Calib& calib,
                                  kitti::ImageSize image);

// One label per object whose projection reaches the image (others are outside the camera's
// view, as in KITTI's label_2): truncation = share of the projected 2D box outside the image,
// occlusion the object's (SceneObject::occluded; 0 for the legacy style, which does not trace
// it), the 2D box the image-clipped projection of the 3D box through `calib`.
std::vector<kitti::Object> scene_labels(const std::vector<SceneObject>& objects,
                                        const kitti::Calib& calib, kitti::ImageSize image);

}  // namespace cn3d
