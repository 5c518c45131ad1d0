// The procedural scene generator (host/synth): determinism, the legacy style's frozen output,
// the camera-view crop against the full scan, labels consistent with the points, the ground
// truth in KITTI's label format, and speed.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <set>
#include <span>
#include <string>
#include <string_view>

#include "host/kitti/export.h"
#include "host/synth/scene.h"
#include "host/synth/scene_labels.h"
#include "host/util/rng.h"

namespace cn3d {
namespace {

// Range noise is at most 3.5 sigma (a sum of four uniforms) of 2 cm, 6 cm on rough terrain.
constexpr float kNoise = 0.08f;

bool same_bits(const PointCloud& a, const PointCloud& b) {
  return a.num_features == b.num_features && a.values.size() == b.values.size() &&
         std::memcmp(a.values.data(), b.values.data(), a.values.size() * sizeof(float)) == 0;
}

uint64_t digest(const PointCloud& cloud) {
  return fnv1a64(std::string_view(reinterpret_cast<const char*>(cloud.values.data()),
                                  cloud.values.size() * sizeof(float)));
}

// Whether a point lies in a box (SceneObject convention) grown by `margin` on every side.
bool inside(const SceneObject& box, std::span<const float> p, float margin) {
  const float c = std::cos(box.yaw), s = std::sin(box.yaw);
  const float dx = p[0] - box.x, dy = p[1] - box.y;
  return std::abs(c * dx + s * dy) <= box.l / 2 + margin &&
         std::abs(-s * dx + c * dy) <= box.w / 2 + margin &&
         std::abs(p[2] - box.z) <= box.h / 2 + margin;
}

// Whether two boxes overlap in 3D (separating axes of their footprints, then heights).
bool overlap(const SceneObject& a, const SceneObject& b) {
  if (std::abs(a.z - b.z) >= (a.h + b.h) / 2) return false;
  const float axes[4][2] = {{std::cos(a.yaw), std::sin(a.yaw)},
                            {-std::sin(a.yaw), std::cos(a.yaw)},
                            {std::cos(b.yaw), std::sin(b.yaw)},
                            {-std::sin(b.yaw), std::cos(b.yaw)}};
  auto reach = [](const SceneObject& o, const float* axis) {
    const float c = std::cos(o.yaw), s = std::sin(o.yaw);
    return std::abs(o.l / 2 * (c * axis[0] + s * axis[1])) +
           std::abs(o.w / 2 * (-s * axis[0] + c * axis[1]));
  };
  for (const auto& axis : axes) {
    const float distance = std::abs((b.x - a.x) * axis[0] + (b.y - a.y) * axis[1]);
    if (distance >= reach(a, axis) + reach(b, axis)) return false;
  }
  return true;
}

bool labelled_class(const std::string& type) {
  return type == "Car" || type == "Van" || type == "Truck" || type == "Pedestrian" ||
         type == "Cyclist";
}

const SyntheticScene& scene(uint64_t seed) {
  static std::map<uint64_t, SyntheticScene> cache;
  auto it = cache.find(seed);
  if (it == cache.end()) it = cache.emplace(seed, make_synthetic_scene({.seed = seed})).first;
  return it->second;
}

TEST(SyntheticScene, SameOptionsSameBits) {
  for (const uint64_t seed : {0ull, 1ull, 12345678901ull}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const SyntheticScene a = make_synthetic_scene({.seed = seed});
    const SyntheticScene b = make_synthetic_scene({.seed = seed});
    EXPECT_TRUE(same_bits(a.points, b.points));
    ASSERT_EQ(a.objects.size(), b.objects.size());
    for (size_t i = 0; i < a.objects.size(); ++i) {
      EXPECT_EQ(a.objects[i].type, b.objects[i].type);
      EXPECT_EQ(std::memcmp(&a.objects[i].x, &b.objects[i].x, 7 * sizeof(float)), 0);
      EXPECT_EQ(a.objects[i].occluded, b.objects[i].occluded);
      EXPECT_EQ(a.objects[i].returns, b.objects[i].returns);
    }
  }
  EXPECT_FALSE(same_bits(scene(0).points, scene(1).points));
}

TEST(SyntheticScene, FiveFeaturesAppendATimeLagOfZero) {
  const PointCloud& four = scene(2).points;
  const PointCloud five = make_synthetic_scene({.seed = 2, .num_features = 5}).points;
  ASSERT_EQ(five.num_features, 5);
  ASSERT_EQ(five.size(), four.size());
  for (size_t i = 0; i < four.size(); ++i) {
    ASSERT_EQ(std::memcmp(five.point(i).data(), four.point(i).data(), 4 * sizeof(float)), 0);
    ASSERT_EQ(five.point(i)[4], 0.0f);
  }
}

// The golden files of tests/data/reference were made from the legacy generator's points: its
// output is pinned (seed 0: 101,170 points, FNV-1a of the float32 bytes as written by `synth`).
TEST(SyntheticScene, LegacyStyleIsFrozen) {
  const SyntheticScene legacy = make_synthetic_scene({.style = SceneStyle::kLegacy});
  EXPECT_EQ(legacy.points.size(), 101170u);
  EXPECT_EQ(digest(legacy.points), 0xb6d196e8befdd67bull);
  EXPECT_EQ(legacy.objects.size(), 10u);
  EXPECT_EQ(make_synthetic_scene({.seed = 3, .style = SceneStyle::kLegacy}).points.size(),
            101136u);  // tests/data/reference/tiny-test-m7-s3.json's points_count
}

TEST(SyntheticScene, BadOptionsAreErrors) {
  EXPECT_THROW(make_synthetic_scene({.num_features = 3}), std::invalid_argument);
  EXPECT_THROW(make_synthetic_scene({.num_features = 3, .style = SceneStyle::kLegacy}),
               std::invalid_argument);
  EXPECT_THROW(make_synthetic_scene({.beams = 0}), std::invalid_argument);
  EXPECT_THROW(make_synthetic_scene({.azimuth_step_deg = 0.0f}), std::invalid_argument);
  EXPECT_THROW(make_synthetic_scene({.max_range = -1.0f}), std::invalid_argument);
}

// The camera view is exactly the full scan's points that project into the image, in order (KITTI's
// velodyne_reduced), and its labels are the full scan's.
TEST(SyntheticScene, CameraViewIsTheFullScanCroppedToTheImage) {
  const kitti::Calib calib = synthetic_calib();
  for (const uint64_t seed : {0ull, 7ull}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const SyntheticScene& camera = scene(seed);
    const SyntheticScene full = make_synthetic_scene({.seed = seed, .camera_view = false});
    EXPECT_GT(full.points.size(), 4 * camera.points.size());
    const PointCloud cropped = kitti::crop_to_image(full.points, calib, kSyntheticImageSize);
    EXPECT_TRUE(same_bits(cropped, camera.points));
    for (size_t i = 0; i < camera.points.size(); ++i) {
      const auto p = camera.points.point(i);
      ASSERT_TRUE(kitti::in_image({p[0], p[1], p[2]}, calib, kSyntheticImageSize)) << i;
    }
    ASSERT_EQ(full.objects.size(), camera.objects.size());
    for (size_t i = 0; i < full.objects.size(); ++i) {
      EXPECT_EQ(full.objects[i].occluded, camera.objects[i].occluded);
      EXPECT_EQ(full.objects[i].returns, camera.objects[i].returns);
    }
  }
}

TEST(SyntheticScene, LooksLikeAReducedKittiFrame) {
  size_t points = 0;
  std::set<std::string> types;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    const SyntheticScene& s = scene(seed);
    points += s.points.size();
    for (const auto& o : s.objects) types.insert(o.type);
    size_t zero = 0;
    for (size_t i = 0; i < s.points.size(); ++i) {
      const auto p = s.points.point(i);
      const float r = p[3];
      ASSERT_GE(r, 0.0f);
      ASSERT_LT(r, 1.0f);
      ASSERT_EQ(static_cast<float>(std::round(r * 100.0) / 100.0), r) << "steps of 0.01";
      zero += r == 0.0f;
      ASSERT_LE(std::hypot(p[0], p[1], p[2]), 120.5f);
    }
    EXPECT_GT(zero, s.points.size() / 20) << "KITTI: about 15 % of reduced points are 0";
    EXPECT_LT(zero, s.points.size() / 2);
  }
  // Reduced KITTI frames hold 16k-21k points (the 32 shared ones).
  EXPECT_GT(points / 12, 12000u);
  EXPECT_LT(points / 12, 24000u);
  EXPECT_EQ(types, (std::set<std::string>{"Car", "Cyclist", "Pedestrian", "Truck", "Van"}));
}

TEST(SyntheticScene, ObjectsAreKittiSizedAndAhead) {
  int cars = 0, parked_or_lane = 0, turned = 0;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    for (const auto& o : scene(seed).objects) {
      SCOPED_TRACE(o.type + " at " + std::to_string(o.x) + ", " + std::to_string(o.y));
      EXPECT_GE(o.x, 3.0f);
      EXPECT_LE(o.x, 70.0f);
      EXPECT_LE(std::abs(o.y), 0.8f * o.x + 1.0f);
      EXPECT_GE(o.yaw, -3.1416f);
      EXPECT_LT(o.yaw, 3.1416f);
      if (o.type != "Car") continue;
      ++cars;
      EXPECT_GE(o.l, 3.2f);
      EXPECT_LE(o.l, 4.9f);
      EXPECT_GE(o.w, 1.5f);
      EXPECT_LE(o.w, 1.9f);
      EXPECT_GE(o.h, 1.3f);
      EXPECT_LE(o.h, 1.8f);
      const float along = std::abs(std::remainder(o.yaw, 3.14159265f));
      (along < 0.25f ? parked_or_lane : turned)++;
    }
  }
  EXPECT_GT(cars, 60);
  EXPECT_GT(parked_or_lane, cars / 2) << "most cars follow the road";
  EXPECT_GT(turned, 0) << "some stand at other angles";
}

// Every point is an object's (inside its box), a structure's (inside its box) or the ground's;
// no structure reaches into a labelled box; each object's occlusion level matches its returns.
TEST(SyntheticScene, LabelsAgreeWithThePoints) {
  for (uint64_t seed = 0; seed < 6; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const SyntheticScene& s = scene(seed);
    std::vector<int> in_box(s.objects.size(), 0);
    size_t ground = 0;
    for (size_t i = 0; i < s.points.size(); ++i) {
      const auto p = s.points.point(i);
      bool claimed = false;
      for (size_t k = 0; k < s.objects.size(); ++k)
        if (inside(s.objects[k], p, kNoise)) {
          ++in_box[k];
          claimed = true;
        }
      for (const auto& box : s.structures) claimed = claimed || inside(box, p, kNoise);
      if (claimed) continue;
      const double road = s.ground.road_height(p[0], p[1]);
      ASSERT_GE(p[2], road - 0.12) << "point " << i << " below the ground";
      ASSERT_LE(p[2], road + s.ground.kerb_height + 0.12)
          << "point " << i << " (" << p[0] << ", " << p[1] << ", " << p[2]
          << ") floats where the scene has nothing";
      ++ground;
    }
    EXPECT_GT(ground, s.points.size() / 5);  // the rest: objects, structures, ground under them
    int clear = 0;
    for (size_t k = 0; k < s.objects.size(); ++k) {
      const SceneObject& o = s.objects[k];
      SCOPED_TRACE(o.type + " " + std::to_string(k));
      ASSERT_TRUE(labelled_class(o.type));
      EXPECT_GE(in_box[k], o.returns);  // its own points, and ground under it
      EXPECT_EQ(o.occluded == 3, o.returns < 5);
      if (o.occluded <= 1) {
        EXPECT_GE(in_box[k], 5);
      }
      clear += o.type == "Car" && o.occluded == 0 && o.returns >= 50;
      for (const auto& box : s.structures) EXPECT_FALSE(overlap(o, box)) << box.type;
      for (size_t j = 0; j < k; ++j) EXPECT_FALSE(overlap(o, s.objects[j])) << j;
    }
    if (seed == 0) {
      EXPECT_GE(clear, 3) << "`detect`'s built-in scene shows several cars";
    }
  }
}

// The label file: every object the camera sees, with KITTI's fields, boxes from the calib.
TEST(SyntheticScene, LabelsInKittiFormat) {
  const kitti::Calib calib = synthetic_calib();
  for (uint64_t seed = 0; seed < 6; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const SyntheticScene& s = scene(seed);
    const auto labels = scene_labels(s.objects, calib, kSyntheticImageSize);
    int moderate_cars = 0;
    size_t next = 0;
    for (const SceneObject& o : s.objects) {
      // Objects ahead are all in view (so all labelled), in the scene's order.
      ASSERT_LT(next, labels.size());
      const kitti::Object& label = labels[next++];
      EXPECT_EQ(label.type, o.type);
      EXPECT_EQ(label.occluded, o.occluded);
      EXPECT_GE(label.truncated, 0.0f);
      EXPECT_LE(label.truncated, 1.0f);
      EXPECT_FALSE(label.score.has_value());
      const Box box = kitti::from_kitti_object(label, calib);
      EXPECT_NEAR(box.x, o.x, 1e-3);
      EXPECT_NEAR(box.y, o.y, 1e-3);
      EXPECT_NEAR(box.z, o.z, 1e-3);
      EXPECT_NEAR(wrap_angle(box.yaw - o.yaw), 0.0, 1e-5);
      const auto projected = kitti::image_box(box, calib, kSyntheticImageSize);
      ASSERT_TRUE(projected);
      for (size_t i = 0; i < 4; ++i) EXPECT_NEAR(label.bbox[i], (*projected)[i], 1e-3);
      moderate_cars += o.type == "Car" && label.occluded <= 1 && label.truncated <= 0.3f &&
                       label.bbox[3] - label.bbox[1] >= 25.0f;
    }
    EXPECT_EQ(next, labels.size());
    EXPECT_GE(moderate_cars, 1);
  }
}

TEST(SyntheticScene, FastEnoughForTraining) {
  const auto start = std::chrono::steady_clock::now();
  for (uint64_t seed = 100; seed < 105; ++seed) make_synthetic_scene({.seed = seed});
  const double each =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() / 5.0;
  const auto full_start = std::chrono::steady_clock::now();
  make_synthetic_scene({.seed = 100, .camera_view = false, .objects_ahead = false});
  const double full =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - full_start).count();
  std::cout << "[ timing   ] camera view " << each * 1e3 << " ms per scene, full scan "
            << full * 1e3 << " ms\n";
  EXPECT_LT(each, 0.5);
  EXPECT_LT(full, 2.0);
}

}  // namespace
}  // namespace cn3d
