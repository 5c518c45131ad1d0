// A procedural LiDAR scene: the runtime's built-in default input (so detection runs on a fresh
// machine with nothing downloaded) and training data made to look like a KITTI scan.
//
// The street style (the default) ray-casts a Velodyne HDL-64E at KITTI's mounting height into a
// generated street: a road with lanes, markings and kerbs on gently sloped, undulating ground;
// sidewalks, buildings with windows, walls, fences, hedges, trees and poles; cars (rounded hull,
// narrower cabin, wheels in arches, windows that drop or weaken returns, bright plates and
// lamps), vans and trucks in lanes, parked rows and lots; pedestrians and cyclists as rough human
// shapes. Beam dropout, ~2 cm range noise and KITTI-like reflectance (0.01 steps, many zeros on
// dark or grazing surfaces). By default it keeps only the points the synthetic camera sees
// (KITTI's velodyne_reduced) and puts the traffic in front of the car. docs/synthetic-scene.md
// describes the distributions.
//
// Seeded and bit-exact: the same options give the same points on every machine (SplitMix64, no
// libc random distributions, each ray's noise drawn from its own stream, no FMA contraction in
// the generator), so a scene's camera view is exactly crop_to_image() of its full scan.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "host/io/point_cloud.h"

namespace cn3d {

// An object of the scene in the runtime's box convention (spec §5): LiDAR frame, geometric
// center, l along the heading, heading counter-clockwise from +x.
struct SceneObject {
  // Labelled objects: "Car", "Van", "Truck", "Pedestrian" or "Cyclist" (KITTI class names).
  // Structures: "Building", "Wall", "Fence", "Hedge", "Tree", "Pole", "Vegetation".
  std::string type;
  float x, y, z, l, w, h, yaw;
  // Labelled objects only, counted on the rays whose hit lies in the synthetic camera's image:
  // KITTI's occlusion level (0 fully visible, 1 partly, 2 largely occluded: the share of the
  // object's rays that reach it first, >= 0.8, >= 0.4, below; 3: fewer than 5 returns) and the
  // object's points in the image.
  int occluded = 0;
  int returns = 0;
};

// The ground: a plane through the sensor's foot with a gentle slope and two long undulations;
// everywhere off the road (the union of a main road strip and an optional crossing one) it is
// raised by the kerb height.
struct SceneGround {
  struct Wave {
    double amplitude = 0.0, kx = 0.0, ky = 0.0, phase = 0.0;
  };
  double z0 = -1.73;  // the road under the sensor
  double slope_x = 0.0, slope_y = 0.0;
  std::array<Wave, 2> waves{};
  double road_cos = 1.0, road_sin = 0.0;      // the main road's direction
  double road_right = -1e9, road_left = 1e9;  // its lateral extent (v = -sin x + cos y)
  double cross_near = 0.0, cross_far = 0.0;   // along-road extent of a crossing road, if any
  double kerb_height = 0.0;

  double road_height(double x, double y) const;  // the road surface, kerb not included
  bool on_road(double x, double y) const;
  double height(double x, double y) const {
    return road_height(x, y) + (on_road(x, y) ? 0.0 : kerb_height);
  }
};

struct SyntheticScene {
  PointCloud points;  // x, y, z, reflectance (then a time lag of 0 with num_features = 5)
  std::vector<SceneObject> objects;     // the labelled classes
  std::vector<SceneObject> structures;  // boxes holding every point of everything else
  SceneGround ground;
};

enum class SceneStyle {
  kStreet,
  // The first generator, frozen bit for bit (golden files were made from it): 64 beams at 0.2
  // degrees, flat ground, 5 car-, 3 pedestrian- and 2 cyclist-sized boxes, 360 degrees, occlusion
  // 0. Only seed and num_features apply.
  kLegacy,
};

struct SceneOptions {
  uint64_t seed = 0;
  // 4: x, y, z, reflectance (KITTI); 5: the same plus a time lag of 0, i.e. a single-sweep
  // nuScenes cloud. Anything else is std::invalid_argument. The first four features are the
  // same bits either way.
  int num_features = 4;
  SceneStyle style = SceneStyle::kStreet;
  // Keep only the points in the synthetic camera's image (synthetic_calib(), 1242 x 375, positive
  // depth), as KITTI's velodyne_reduced; false: the full 360-degree scan.
  bool camera_view = true;
  // Traffic and people in front of the car (x 3..70 m, |y| up to about 0.7 x), else all around.
  // The street, buildings and vegetation are the same either way.
  bool objects_ahead = true;
  int beams = 64;  // 64: the HDL-64E's elevations; other counts spread over the same fan
  float azimuth_step_deg = 0.18f;  // KITTI's HDL-64E at 10 Hz; 0.05..2 degrees
  float sensor_height = 1.73f;     // metres above the ground (KITTI's Velodyne)
  float max_range = 120.0f;
};

SyntheticScene make_synthetic_scene(const SceneOptions& options);

}  // namespace cn3d
