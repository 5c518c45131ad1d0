// A procedural LiDAR scene: the runtime's built-in default input, so detection runs on a fresh
// machine with nothing downloaded. A 64-beam spinning sensor at KITTI's mounting height casts
// rays at a flat ground and a few car-, pedestrian- and cyclist-sized boxes. Seeded: the same
// seed gives the same points, bit for bit, on every machine (no libc random distributions).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "host/io/point_cloud.h"

namespace cn3d {

// An object of the scene in the runtime's box convention (spec §5): LiDAR frame, geometric
// center, l along the heading, heading counter-clockwise from +x.
struct SceneObject {
  std::string type;  // "Car", "Pedestrian" or "Cyclist" (KITTI class names)
  float x, y, z, l, w, h, yaw;
};

struct SyntheticScene {
  PointCloud points;  // x, y, z, reflectance (then a time lag of 0 with num_features = 5)
  std::vector<SceneObject> objects;
};

struct SceneOptions {
  uint64_t seed = 0;
  // 4: x, y, z, reflectance (KITTI); 5: the same plus a time lag of 0, i.e. a single-sweep
  // nuScenes cloud. Anything else is std::invalid_argument. The first four features are the
  // same bits either way.
  int num_features = 4;
  int beams = 64;
  float azimuth_step_deg = 0.2f;
  float sensor_height = 1.73f;  // metres above the ground (KITTI's Velodyne)
  float max_range = 100.0f;
  int cars = 5;
  int pedestrians = 3;
  int cyclists = 2;
};

SyntheticScene make_synthetic_scene(const SceneOptions& options);

}  // namespace cn3d
