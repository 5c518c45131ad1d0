#include <iostream>

#include "host/cli/commands.h"
#include "host/kitti/calib.h"
#include "host/kitti/label.h"
#include "host/synth/scene.h"
#include "host/synth/scene_labels.h"

namespace cn3d::cli {

int run_synth(const Args& args) {
  SceneOptions options;
  options.seed = static_cast<uint64_t>(args.get_int("seed", 0, 0, INT64_MAX));
  options.num_features = static_cast<int>(args.get_int("features", 4, 4, 5));
  const std::string scene_style = args.get_or("scene", "street");
  if (scene_style != "street" && scene_style != "legacy")
    throw UsageError("--scene must be street or legacy, got '" + scene_style + "'");
  if (scene_style == "legacy") options.style = SceneStyle::kLegacy;
  const std::string view = args.get_or("view", "camera");
  if (view != "camera" && view != "full")
    throw UsageError("--view must be camera or full, got '" + view + "'");
  if (options.style == SceneStyle::kLegacy && args.has("view"))
    throw UsageError("--view does not apply to --scene legacy (always the full scan)");
  options.camera_view = view == "camera";
  options.objects_ahead = view == "camera";
  const std::string output = args.required("output");
  const SyntheticScene scene = make_synthetic_scene(options);
  write_point_file(output, scene.points);
  std::cout << "wrote " << scene.points.size() << " points (" << scene.points.num_features
            << " features), " << scene.objects.size() << " objects to " << output << "\n";
  const kitti::Calib calib = synthetic_calib();
  if (const auto labels = args.get("labels")) {
    const auto objects = scene_labels(scene.objects, calib, kSyntheticImageSize);
    kitti::write_file(*labels, objects);
    std::cout << "wrote " << objects.size() << " KITTI labels (objects in the camera's view) to "
              << *labels << "\n";
  }
  if (const auto calib_path = args.get("calib")) {
    kitti::write_calib(*calib_path, calib);
    std::cout << "wrote the scene's calibration to " << *calib_path << " (image "
              << kSyntheticImageSize.width << "x" << kSyntheticImageSize.height << ")\n";
  }
  return 0;
}

}  // namespace cn3d::cli
