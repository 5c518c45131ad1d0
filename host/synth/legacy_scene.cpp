#include "host/synth/legacy_scene.h"

#include <cmath>
#include <numbers>

#include "host/util/rng.h"

namespace cn3d {
namespace {

using Rng = SplitMix64;

// The generator's settings when it was the only one (its SceneOptions defaults then).
constexpr int kBeams = 64;
constexpr float kAzimuthStepDeg = 0.2f;
constexpr float kSensorHeight = 1.73f;
constexpr float kMaxRange = 100.0f;
constexpr int kCars = 5, kPedestrians = 3, kCyclists = 2;

struct Ray {
  double ox, oy, oz, dx, dy, dz;
};

// Distance along the ray to the box surface, or a negative value if it misses (slab test in the
// box's own frame).
double hit_box(const Ray& ray, const SceneObject& box) {
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  const double px = ray.ox - box.x, py = ray.oy - box.y, pz = ray.oz - box.z;
  const double o[3] = {c * px + s * py, -s * px + c * py, pz};
  const double d[3] = {c * ray.dx + s * ray.dy, -s * ray.dx + c * ray.dy, ray.dz};
  const double half[3] = {box.l / 2.0, box.w / 2.0, box.h / 2.0};
  double t_near = -1e30, t_far = 1e30;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (std::abs(o[a]) > half[a]) return -1.0;
      continue;
    }
    double t0 = (-half[a] - o[a]) / d[a], t1 = (half[a] - o[a]) / d[a];
    if (t0 > t1) std::swap(t0, t1);
    t_near = std::max(t_near, t0);
    t_far = std::min(t_far, t1);
  }
  if (t_near > t_far || t_far <= 0.0) return -1.0;
  return t_near > 0.0 ? t_near : -1.0;
}

bool overlaps(const SceneObject& a, const SceneObject& b) {
  // Bounding circles with a margin: objects never touch, so each stays a separate target.
  const float ra = std::hypot(a.l, a.w) / 2.0f, rb = std::hypot(b.l, b.w) / 2.0f;
  return std::hypot(a.x - b.x, a.y - b.y) < ra + rb + 1.0f;
}

std::vector<SceneObject> place_objects(Rng& rng) {
  struct Kind {
    const char* type;
    int count;
    float l, w, h;
  };
  const Kind kinds[] = {{"Car", kCars, 3.9f, 1.6f, 1.56f},
                        {"Pedestrian", kPedestrians, 0.8f, 0.6f, 1.73f},
                        {"Cyclist", kCyclists, 1.76f, 0.6f, 1.73f}};
  std::vector<SceneObject> objects;
  for (const Kind& kind : kinds) {
    for (int i = 0; i < kind.count; ++i) {
      for (int attempt = 0; attempt < 100; ++attempt) {
        const float scale = rng.uniform(0.9f, 1.1f);
        SceneObject object{kind.type,
                           rng.uniform(5.0f, 60.0f),
                           rng.uniform(-25.0f, 25.0f),
                           0.0f,
                           kind.l * scale,
                           kind.w * scale,
                           kind.h * scale,
                           rng.uniform(-std::numbers::pi_v<float>, std::numbers::pi_v<float>)};
        object.z = -kSensorHeight + object.h / 2.0f;
        bool free = true;
        for (const auto& other : objects) free = free && !overlaps(object, other);
        if (free) {
          objects.push_back(object);
          break;
        }
      }
    }
  }
  return objects;
}

}  // namespace

SyntheticScene make_legacy_scene(uint64_t seed, int num_features) {
  Rng rng(seed);
  SyntheticScene scene;
  scene.objects = place_objects(rng);
  scene.points.num_features = num_features;
  scene.ground.z0 = -kSensorHeight;

  // HDL-64E-like elevation fan: +2 deg down to -24.8 deg.
  const double top = 2.0 * std::numbers::pi / 180.0, bottom = -24.8 * std::numbers::pi / 180.0;
  const int steps = static_cast<int>(std::lround(360.0 / kAzimuthStepDeg));
  for (int beam = 0; beam < kBeams; ++beam) {
    const double elevation = top + (bottom - top) * beam / static_cast<double>(kBeams - 1);
    for (int step = 0; step < steps; ++step) {
      const double azimuth = static_cast<double>(step) * kAzimuthStepDeg * std::numbers::pi / 180.0;
      const Ray ray{0.0,
                    0.0,
                    0.0,
                    std::cos(elevation) * std::cos(azimuth),
                    std::cos(elevation) * std::sin(azimuth),
                    std::sin(elevation)};
      double range = ray.dz < 0.0 ? -kSensorHeight / ray.dz : -1.0;  // ground plane
      float reflectance = rng.uniform(0.05f, 0.35f);
      for (const auto& object : scene.objects) {
        const double t = hit_box(ray, object);
        if (t > 0.0 && (range < 0.0 || t < range)) {
          range = t;
          reflectance = rng.uniform(0.3f, 0.9f);
        }
      }
      if (range <= 0.0 || range > kMaxRange) continue;
      range += rng.uniform(-0.02f, 0.02f);  // range noise of a real sensor, ~2 cm
      scene.points.values.insert(
          scene.points.values.end(),
          {static_cast<float>(ray.dx * range), static_cast<float>(ray.dy * range),
           static_cast<float>(ray.dz * range), reflectance});
      if (num_features == 5) scene.points.values.push_back(0.0f);  // time lag: one sweep
    }
  }
  return scene;
}

}  // namespace cn3d
