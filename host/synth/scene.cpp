// The street style's scanner: casts the HDL-64E's rays into the world street.cpp builds, ring by
// ring (as KITTI's files are ordered), and turns hits into points with dropout, range noise and
// reflectance; counts each labelled object's rays for its occlusion level.
#include "host/synth/scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include "host/kitti/export.h"
#include "host/synth/legacy_scene.h"
#include "host/synth/scene_labels.h"
#include "host/synth/world.h"

namespace cn3d {

double SceneGround::road_height(double x, double y) const {
  double z = z0 + slope_x * x + slope_y * y;
  for (const Wave& wave : waves)
    z += wave.amplitude * (std::sin(wave.kx * x + wave.ky * y + wave.phase) - std::sin(wave.phase));
  return z;
}

bool SceneGround::on_road(double x, double y) const {
  const double v = -road_sin * x + road_cos * y;
  if (v >= road_right && v <= road_left) return true;
  const double u = road_cos * x + road_sin * y;
  return cross_far > cross_near && u >= cross_near && u <= cross_far;
}

namespace {

using namespace synth;

constexpr double kDegree = std::numbers::pi / 180.0;
constexpr double kInf = std::numeric_limits<double>::infinity();

// Elevations (degrees) of the beams from the top: the HDL-64E's upper block of 32 lasers from
// +2 to -8.33 degrees and lower block from -8.83 to -24.9, each laser a little off its nominal
// angle (a fixed table, as one sensor's calibration); other counts spread over the same fan.
std::vector<double> beam_elevations(int beams) {
  std::vector<double> elevations;
  for (int beam = 0; beam < beams; ++beam) {
    double degrees;
    if (beams == 64) {
      degrees = beam < 32 ? 2.0 - beam * (10.33 / 31.0) : -8.83 - (beam - 32) * (16.07 / 31.0);
    } else {
      degrees = 2.0 - beam * (26.9 / std::max(beams - 1, 1));
    }
    SplitMix64 calibration(0xC0FFEEull + static_cast<uint64_t>(beam));
    degrees += 0.06 * (calibration.unit() - 0.5);
    elevations.push_back(degrees * kDegree);
  }
  return elevations;
}

// Per-beam share of rays with no return: most lasers lose ~1 %, a few many more.
double beam_dropout(int beam) {
  SplitMix64 calibration(0xDECAFull + static_cast<uint64_t>(beam));
  const double u = calibration.unit();
  return 0.008 + 0.08 * u * u * u * u;
}

// About N(0, 1) from four uniforms (arithmetic only).
double normal(SplitMix64& rng) {
  return (rng.unit() + rng.unit() + rng.unit() + rng.unit() - 2.0) * 1.7320508075688772;
}

// What a surface returns: its look at the hit and the distance to report.
struct Surface {
  double albedo, zero_share, grazing, cosine, t, roughness = 0.0;
};

// The ground along a ray: the first meeting with the road surface, the kerb faces or the
// raised ground off the road, before `limit`.
class GroundTracer {
 public:
  explicit GroundTracer(const World& world) : world_(world), ground_(world.ground) {}

  bool hit(const Ray& ray, double limit, Surface& surface) const {
    const double kerb = ground_.kerb_height;
    const double t_raised = trace(ray, kerb, 0.0, limit);
    if (t_raised < 0.0) return false;
    const double x = t_raised * ray.dx, y = t_raised * ray.dy;
    if (!ground_.on_road(x, y)) {
      off_road(ray, x, y, t_raised, surface);
      return true;
    }
    const double t_road = kerb > 0.0 ? trace(ray, 0.0, t_raised, limit) : t_raised;
    bool main_edge = true;
    const double exit = road_exit(ray, t_raised, main_edge);
    if (kerb > 0.0 && exit < (t_road < 0.0 ? limit : t_road)) {
      const Material& m = world_.look.kerb;
      const double du = ground_.road_cos * ray.dx + ground_.road_sin * ray.dy;
      const double dv = -ground_.road_sin * ray.dx + ground_.road_cos * ray.dy;
      surface = {m.albedo, m.zero_share, m.grazing, std::abs(main_edge ? dv : du), exit};
      return true;
    }
    if (t_road < 0.0) return false;
    const double rx = t_road * ray.dx, ry = t_road * ray.dy;
    const Material& m = marking(rx, ry) ? world_.look.marking : world_.look.road;
    surface = {m.albedo, m.zero_share, m.grazing, cosine(ray, rx, ry), t_road};
    return true;
  }

 private:
  void gradient(double x, double y, double& gx, double& gy) const {
    gx = ground_.slope_x;
    gy = ground_.slope_y;
    for (const auto& wave : ground_.waves) {
      const double c = wave.amplitude * std::cos(wave.kx * x + wave.ky * y + wave.phase);
      gx += c * wave.kx;
      gy += c * wave.ky;
    }
  }

  double cosine(const Ray& ray, double x, double y) const {
    double gx, gy;
    gradient(x, y, gx, gy);
    return std::abs(-gx * ray.dx - gy * ray.dy + ray.dz) / std::sqrt(gx * gx + gy * gy + 1.0);
  }

  // The first t in [start, limit] where the ray meets road_height + lift, or -1: steps that
  // cannot pass the surface (the ray falls at most gradient_bound - dz per metre below it), then
  // two Newton steps.
  double trace(const Ray& ray, double lift, double start, double limit) const {
    const double fall = world_.gradient_bound - ray.dz;
    if (fall <= 0.0) return -1.0;
    double t = start;
    for (int i = 0; i < 400; ++i) {
      const double x = t * ray.dx, y = t * ray.dy;
      double f = t * ray.dz - ground_.road_height(x, y) - lift;
      if (f < 0.01) {
        for (int k = 0; k < 2; ++k) {
          double gx, gy;
          gradient(t * ray.dx, t * ray.dy, gx, gy);
          const double slope = ray.dz - gx * ray.dx - gy * ray.dy;
          if (slope >= 0.0) break;
          t -= f / slope;
          f = t * ray.dz - ground_.road_height(t * ray.dx, t * ray.dy) - lift;
        }
        return t <= limit ? t : -1.0;
      }
      t += f / fall;
      if (t > limit) return -1.0;
    }
    return -1.0;
  }

  // Where the ray, on the road at t, leaves it (the end of that stretch of road along the ray);
  // main_edge says whether through the main road's edge or the crossing road's.
  double road_exit(const Ray& ray, double t, bool& main_edge) const {
    const double dv = -ground_.road_sin * ray.dx + ground_.road_cos * ray.dy;
    const double du = ground_.road_cos * ray.dx + ground_.road_sin * ray.dy;
    const double main_end = dv > 0.0   ? ground_.road_left / dv
                            : dv < 0.0 ? ground_.road_right / dv
                                       : kInf;
    double cross_begin = kInf, cross_end = -kInf;
    if (ground_.cross_far > ground_.cross_near && du != 0.0) {
      cross_begin = ground_.cross_near / du;
      cross_end = ground_.cross_far / du;
      if (cross_begin > cross_end) std::swap(cross_begin, cross_end);
    }
    main_edge = true;
    if (t < main_end) {
      if (cross_begin <= main_end && main_end < cross_end) {
        main_edge = false;
        return cross_end;
      }
      return main_end;
    }
    main_edge = false;
    return t >= cross_begin && t < cross_end ? cross_end : t;
  }

  bool marking(double x, double y) const {
    const double u = ground_.road_cos * x + ground_.road_sin * y;
    const double v = -ground_.road_sin * x + ground_.road_cos * y;
    if (ground_.cross_far > ground_.cross_near && u >= ground_.cross_near && u <= ground_.cross_far)
      return false;
    const GroundLook& look = world_.look;
    for (double line : look.edge_lines)
      if (std::abs(v - line) < 0.075) return true;
    for (double line : look.lane_lines)
      if (std::abs(v - line) < 0.075) {
        const double along = std::fmod(u - look.dash_phase, look.dash_period);
        return (along < 0.0 ? along + look.dash_period : along) < look.dash_length;
      }
    return false;
  }

  void off_road(const Ray& ray, double x, double y, double t, Surface& surface) const {
    const double u = ground_.road_cos * x + ground_.road_sin * y;
    const double v = -ground_.road_sin * x + ground_.road_cos * y;
    double distance = v > ground_.road_left ? v - ground_.road_left : ground_.road_right - v;
    if (ground_.cross_far > ground_.cross_near)
      distance = std::min(distance,
                          u < ground_.cross_near ? ground_.cross_near - u : u - ground_.cross_far);
    const bool sidewalk = distance < world_.look.sidewalk_width;
    const Material& m = sidewalk ? world_.look.sidewalk : world_.look.terrain;
    surface = {m.albedo,  m.zero_share,
               m.grazing, cosine(ray, x, y),
               t,         sidewalk ? 0.0 : world_.look.terrain_roughness};
  }

  const World& world_;
  const SceneGround& ground_;
};

// A return from behind or at glass: dropped (false), weak at the glass, or from inside.
bool through_glass(double drop, double weak, const Hit& hit, SplitMix64& rng, Surface& surface) {
  const double u = rng.unit();
  if (u < drop) return false;
  if (u < drop + weak) {
    surface = {0.03, 0.5, 0.05, hit.cosine, hit.t};
  } else {
    const double depth = std::min(hit.t_exit - hit.t, 4.0) * (0.1 + 0.8 * rng.unit());
    surface = {0.15, 0.2, 0.05, 0.3 + 0.7 * rng.unit(), hit.t + depth};
  }
  return true;
}

// How an entity's surface returns the ray (false: no return).
bool resolve(const Material& m, const Hit& hit, SplitMix64& rng, Surface& surface) {
  surface = {m.albedo, m.zero_share, m.grazing, hit.cosine, hit.t};
  const double x = hit.local[0], y = hit.local[1], z = hit.local[2];
  switch (m.kind) {
    case MaterialKind::kSolid:
    case MaterialKind::kFoliage:
    case MaterialKind::kMesh:
      return true;
    case MaterialKind::kGlass:
      return through_glass(m.p[0], m.p[1], hit, rng, surface);
    case MaterialKind::kVehicleFront:
    case MaterialKind::kVehicleRear:
      if (std::abs(y) < m.p[0] && z > m.p[1] && z < m.p[2]) {
        surface.albedo = 0.93;  // retro-reflective number plate
        surface.zero_share = 0.0;
        surface.grazing = 0.02;
      } else if (std::abs(y) > m.p[3] && z > m.p[4] && z < m.p[5]) {
        surface.albedo = m.kind == MaterialKind::kVehicleFront ? 0.55 : 0.7;  // lamps
        surface.zero_share = 0.05;
        surface.grazing = 0.05;
      }
      return true;
    case MaterialKind::kCabinSide:
      if (std::abs(x - m.p[0]) < 0.07 || x < m.p[1]) return true;  // pillar or panel
      return through_glass(m.p[2], m.p[3], hit, rng, surface);
    case MaterialKind::kFacade: {
      if (std::abs(hit.normal[2]) > 0.5 || z < m.p[4]) return true;  // roof, ground floor
      const double s = std::abs(hit.normal[0]) > std::abs(hit.normal[1]) ? y : x;
      double column = std::fmod(s - m.p[5], m.p[0]), floor = std::fmod(z - m.p[4], m.p[2]);
      if (column < 0.0) column += m.p[0];
      if (column < m.p[1] && floor < m.p[3]) return through_glass(0.45, 0.25, hit, rng, surface);
      return true;
    }
  }
  return true;
}

// KITTI-like reflectance in steps of 0.01: zero for a share of returns that grows as the
// incidence grazes and with range (weak echoes; darker surfaces sooner), else the albedo, a
// little dimmed off-normal, with 25 % noise.
float reflectance(const Surface& s, SplitMix64& rng) {
  const double graze = std::exp(-(s.cosine / s.grazing) * (s.cosine / s.grazing));
  const double far = s.t * s.t / (45.0 * 45.0 * std::max(s.albedo, 0.01) / 0.25);
  const double weak = far * far / (1.0 + far * far);
  const double zero = 1.0 - (1.0 - s.zero_share) * (1.0 - graze) * (1.0 - weak);
  if (rng.unit() < zero) return 0.0f;
  const double value = s.albedo * (0.85 + 0.15 * s.cosine) * (1.0 + 0.25 * normal(rng));
  return static_cast<float>(std::clamp(std::round(value * 100.0), 0.0, 99.0) / 100.0);
}

// Whether a weak echo still registers: near certain within the range a surface of this
// albedo and incidence allows (150 m at 0.1), falling off steeply beyond.
bool registers(const Surface& s, SplitMix64& rng) {
  const double reach = 150.0 * std::sqrt(std::max(s.albedo * s.cosine, 1e-6) / 0.1);
  const double ratio = s.t / reach;
  const double r3 = ratio * ratio * ratio;
  return rng.unit() < 1.0 / (1.0 + r3 * r3);
}

void validate_street(const SceneOptions& options) {
  if (options.beams < 1 || options.beams > 256)
    throw std::invalid_argument("synthetic scene: beams must be in 1..256, not " +
                                std::to_string(options.beams));
  if (!(options.azimuth_step_deg >= 0.05f && options.azimuth_step_deg <= 2.0f))
    throw std::invalid_argument("synthetic scene: azimuth_step_deg must be in 0.05..2");
  if (!(options.sensor_height > 0.2f && options.sensor_height < 5.0f))
    throw std::invalid_argument("synthetic scene: sensor_height must be in 0.2..5 m");
  if (!(options.max_range > 1.0f && options.max_range <= 250.0f))
    throw std::invalid_argument("synthetic scene: max_range must be in 1..250 m");
}

SyntheticScene scan_street(const SceneOptions& options) {
  World world = build_street(options);
  const kitti::Calib calib = synthetic_calib();
  const kitti::ImageSize image = kSyntheticImageSize;
  const std::vector<double> elevations = beam_elevations(options.beams);
  const int steps = static_cast<int>(std::lround(360.0 / options.azimuth_step_deg));
  const double step = 2.0 * std::numbers::pi / steps;
  const double max_range = options.max_range;

  // Which entities each azimuth column can meet (by their bounding spheres), in entity order,
  // and the elevations each can be met at.
  struct Elevations {
    double lo, hi;
  };
  std::vector<Elevations> elevation_bounds;
  std::vector<std::vector<uint32_t>> columns(static_cast<size_t>(steps));
  for (size_t i = 0; i < world.entities.size(); ++i) {
    const Entity& e = world.entities[i];
    const double horizontal = std::hypot(e.centre[0], e.centre[1]);
    const double distance = std::hypot(horizontal, e.centre[2]);
    const double elevation = std::atan2(e.centre[2], horizontal);
    const double spread = distance > e.radius ? std::asin(e.radius / distance) : 4.0;
    elevation_bounds.push_back({elevation - spread, elevation + spread});
    int first = 0, last = steps - 1;
    if (horizontal > e.radius + 0.05) {
      const double azimuth = std::atan2(e.centre[1], e.centre[0]);
      const double half = std::asin(e.radius / horizontal);
      first = static_cast<int>(std::floor((azimuth - half) / step)) - 1;
      last = std::min(static_cast<int>(std::ceil((azimuth + half) / step)) + 1, first + steps - 1);
    }
    for (int k = first; k <= last; ++k)
      columns[static_cast<size_t>((k % steps + steps) % steps)].push_back(static_cast<uint32_t>(i));
  }

  // The columns to cast: all, or those that can reach the camera's image (its half field of
  // view plus a margin for the camera's offset from the sensor), in the same order.
  std::vector<int> cast;
  const double half_view =
      std::atan(std::max(calib.P2(0, 2), image.width - calib.P2(0, 2)) / calib.P2(0, 0)) +
      6.0 * kDegree;
  const int reach = static_cast<int>(std::ceil(half_view / step));
  for (int s = 0; s < steps; ++s)
    if (!options.camera_view || 2 * reach + 1 >= steps || s <= reach || s >= steps - reach)
      cast.push_back(s);
  std::vector<double> cos_azimuth(static_cast<size_t>(steps)), sin_azimuth(cos_azimuth.size());
  for (int s = 0; s < steps; ++s) {
    cos_azimuth[static_cast<size_t>(s)] = std::cos(s * step);
    sin_azimuth[static_cast<size_t>(s)] = std::sin(s * step);
  }

  const uint64_t ray_seed = SplitMix64(options.seed ^ 0x7261797365656400ull).next();
  const GroundTracer ground(world);
  std::vector<int> expected(world.objects.size(), 0), visible(expected), returns(expected);
  auto seen = [&](double x, double y, double z) {
    return kitti::in_image({x, y, z}, calib, image);
  };

  SyntheticScene scene;
  scene.points.num_features = options.num_features;
  for (size_t beam = 0; beam < elevations.size(); ++beam) {
    const double elevation = elevations[beam];
    const double ce = std::cos(elevation), se = std::sin(elevation);
    const double dropout = beam_dropout(static_cast<int>(beam));
    for (const int s : cast) {
      SplitMix64 rng(SplitMix64(ray_seed ^ (beam << 32 | static_cast<uint64_t>(s))).next());
      const Ray ray{ce * cos_azimuth[static_cast<size_t>(s)],
                    ce * sin_azimuth[static_cast<size_t>(s)], se};
      Hit best;
      best.t = max_range;
      int owner = -1;
      for (const uint32_t id : columns[static_cast<size_t>(s)]) {
        if (elevation < elevation_bounds[id].lo || elevation > elevation_bounds[id].hi) continue;
        const Entity& e = world.entities[id];
        const double along = e.centre[0] * ray.dx + e.centre[1] * ray.dy + e.centre[2] * ray.dz;
        const double off = e.centre[0] * e.centre[0] + e.centre[1] * e.centre[1] +
                           e.centre[2] * e.centre[2] - along * along;
        if (along < -e.radius || off > e.radius * e.radius) continue;
        const Hit hit = intersect(world, e, ray, rng);
        if (!hit.found || hit.t >= max_range) continue;
        if (e.label >= 0 && seen(hit.t * ray.dx, hit.t * ray.dy, hit.t * ray.dz))
          ++expected[static_cast<size_t>(e.label)];
        if (hit.t < best.t) {
          best = hit;
          owner = static_cast<int>(id);
        }
      }
      Surface surface;
      if (ground.hit(ray, best.t, surface)) {
        owner = -1;
      } else if (owner < 0) {
        continue;  // sky
      } else {
        const Material& m = world.materials[best.material];
        const int label = world.entities[static_cast<size_t>(owner)].label;
        if (label >= 0 && seen(best.t * ray.dx, best.t * ray.dy, best.t * ray.dz))
          ++visible[static_cast<size_t>(label)];
        if (!resolve(m, best, rng, surface) || surface.t >= max_range) continue;
      }
      if (!registers(surface, rng) || rng.unit() < dropout) continue;
      const double range = surface.t + (0.02 + surface.roughness) * normal(rng);
      const float value = reflectance(surface, rng);
      const float x = static_cast<float>(ray.dx * range), y = static_cast<float>(ray.dy * range),
                  z = static_cast<float>(ray.dz * range);
      const bool in_view = seen(x, y, z);
      if (options.camera_view && !in_view) continue;
      scene.points.values.insert(scene.points.values.end(), {x, y, z, value});
      if (options.num_features == 5) scene.points.values.push_back(0.0f);  // time lag: one sweep
      if (owner >= 0 && in_view) {
        const int label = world.entities[static_cast<size_t>(owner)].label;
        if (label >= 0) ++returns[static_cast<size_t>(label)];
      }
    }
  }

  for (size_t i = 0; i < world.objects.size(); ++i) {
    SceneObject& object = world.objects[i];
    object.returns = returns[i];
    const double share = expected[i] > 0 ? static_cast<double>(visible[i]) / expected[i] : 0.0;
    object.occluded = returns[i] < 5 ? 3 : share >= 0.8 ? 0 : share >= 0.4 ? 1 : 2;
  }
  scene.objects = std::move(world.objects);
  scene.structures = std::move(world.structures);
  scene.ground = world.ground;
  return scene;
}

}  // namespace

SyntheticScene make_synthetic_scene(const SceneOptions& options) {
  if (options.num_features != 4 && options.num_features != 5)
    throw std::invalid_argument("synthetic scene: num_features must be 4 or 5, not " +
                                std::to_string(options.num_features));
  if (options.style == SceneStyle::kLegacy)
    return make_legacy_scene(options.seed, options.num_features);
  validate_street(options);
  return scan_street(options);
}

}  // namespace cn3d
