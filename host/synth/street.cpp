// The street style's layout: road cross-section and ground, structures along the road, traffic
// (lanes, parked rows, lots, a crossing road) and people, each built from convex solids and
// ellipsoids. Positions are drawn in the road's frame (u along it, v to its left) and turned
// into the LiDAR frame by the road's heading. docs/synthetic-scene.md lists the distributions.
#include <algorithm>
#include <cmath>
#include <numbers>
#include <span>

#include "host/decode/boxes.h"
#include "host/synth/scene_labels.h"
#include "host/synth/world.h"

namespace cn3d::synth {
namespace {

constexpr double kPi = std::numbers::pi;

// Independent streams per layer, so that e.g. objects_ahead changes the traffic but not the
// street around it.
enum Stream : uint64_t { kStreetStream = 1, kStructureStream, kTrafficStream, kPeopleStream };

class Random {
 public:
  Random(uint64_t seed, Stream stream)
      : rng_(SplitMix64(seed ^ (static_cast<uint64_t>(stream) * 0xD1B54A32D192ED03ull)).next()) {}
  double unit() { return rng_.unit(); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * rng_.unit(); }
  bool chance(double p) { return rng_.unit() < p; }
  int integer(int lo, int hi) {  // lo..hi inclusive
    return lo + static_cast<int>(rng_.next() % static_cast<uint64_t>(hi - lo + 1));
  }
  // About N(0, 1): the sum of four uniforms, scaled (arithmetic only: bit-exact everywhere).
  double normal() {
    const double sum = rng_.unit() + rng_.unit() + rng_.unit() + rng_.unit();
    return (sum - 2.0) * 1.7320508075688772;
  }
  double normal(double mean, double sigma, double lo, double hi) {
    return std::clamp(mean + sigma * normal(), lo, hi);
  }
  // An index drawn with the given weights.
  size_t pick(std::span<const double> weights) {
    double total = 0.0;
    for (double w : weights) total += w;
    double u = rng_.unit() * total;
    for (size_t i = 0; i + 1 < weights.size(); ++i) {
      if (u < weights[i]) return i;
      u -= weights[i];
    }
    return weights.size() - 1;
  }

 private:
  SplitMix64 rng_;
};

enum class Area { kCity, kResidential, kRoad };

Material solid(double albedo, double zero_share, double grazing = 0.08) {
  Material m;
  m.albedo = static_cast<float>(albedo);
  m.zero_share = static_cast<float>(zero_share);
  m.grazing = static_cast<float>(grazing);
  return m;
}

Material special(MaterialKind kind, double albedo, double zero_share,
                 std::initializer_list<double> p) {
  Material m = solid(albedo, zero_share);
  m.kind = kind;
  size_t i = 0;
  for (double v : p) m.p[i++] = static_cast<float>(v);
  return m;
}

// An oriented footprint with a height range, for keeping things apart.
struct Footprint {
  double x, y, half_l, half_w, c, s, z0, z1;
};

bool overlap(const Footprint& a, const Footprint& b, double margin) {
  if (a.z1 + margin <= b.z0 || b.z1 + margin <= a.z0) return false;
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double axes[4][2] = {{a.c, a.s}, {-a.s, a.c}, {b.c, b.s}, {-b.s, b.c}};
  for (const auto& axis : axes) {
    const double distance = std::abs(dx * axis[0] + dy * axis[1]);
    auto reach = [&](const Footprint& f) {
      return std::abs(f.half_l * (f.c * axis[0] + f.s * axis[1])) +
             std::abs(f.half_w * (-f.s * axis[0] + f.c * axis[1]));
    };
    if (distance > reach(a) + reach(b) + margin) return false;
  }
  return true;
}

// The road's cross-section, in its frame (v to the left of the ego's lane centre).
struct Road {
  Area area = Area::kCity;
  double heading = 0.0, c = 1.0, s = 0.0;
  double lane_width = 3.5;
  int lanes = 2, forward_lanes = 1, ego_lane = 0;
  double lanes_right = 0.0, lanes_left = 0.0;  // outer edges of the driving lanes
  bool park_right = false, park_left = false;
  double park_width = 2.2;
  double right = 0.0, left = 0.0;  // road (kerb) edges
  double sidewalk = 0.0;
  bool cross = false;
  double cross_u = 0.0, cross_width = 0.0;

  double lane_centre(int lane) const { return (lane - ego_lane) * lane_width; }
  void to_lidar(double u, double v, double& x, double& y) const {
    x = c * u - s * v;
    y = s * u + c * v;
  }
  bool in_cross(double u, double margin) const {
    return cross && std::abs(u - cross_u) < cross_width / 2 + margin;
  }
  // Roadside structures keep out of the crossing road, its sidewalks and a metre beyond.
  double cross_start() const { return cross_u - cross_width / 2 - sidewalk - 1.0; }
  double cross_end() const { return cross_u + cross_width / 2 + sidewalk + 1.0; }
  // u, or past the crossing if u is in it.
  double skip_cross(double u) const {
    return cross && u > cross_start() && u < cross_end() ? cross_end() + 0.5 : u;
  }
  // A stretch of `length` from u, shortened to end before the crossing.
  double fit_before_cross(double u, double length) const {
    return cross && u < cross_start() ? std::min(length, cross_start() - u) : length;
  }
};

class Layout {
 public:
  Layout(const SceneOptions& options) : options_(options) {}

  World build() {
    plan_road();
    plan_ground();
    // The ego car, kept clear of everything.
    occupied_.push_back({-0.45, 0.0, 2.75, 1.25, 1.0, 0.0, -3.0, 3.0});
    Random structures(options_.seed, kStructureStream);
    for (int side : {-1, 1}) build_roadside(structures, side);
    street_end(structures);
    Random traffic(options_.seed, kTrafficStream);
    place_traffic(traffic);
    Random people(options_.seed, kPeopleStream);
    place_people(people);
    return std::move(world_);
  }

 private:
  // ---- The road and the ground.

  void plan_road() {
    Random r(options_.seed, kStreetStream);
    Road& road = road_;
    const double areas[] = {0.4, 0.4, 0.2};
    road.area = static_cast<Area>(r.pick(areas));
    road.heading = r.chance(0.85) ? r.normal(0.0, 0.03, -0.08, 0.08) : r.uniform(-0.2, 0.2);
    road.c = std::cos(road.heading);
    road.s = std::sin(road.heading);
    bool two_way = true;
    switch (road.area) {
      case Area::kCity: {
        const double lanes[] = {0.45, 0.25, 0.3};
        road.lanes = 2 + static_cast<int>(r.pick(lanes));
        road.lane_width = r.uniform(3.0, 3.6);
        two_way = r.chance(0.8);
        road.park_right = r.chance(0.75);
        road.park_left = r.chance(0.6);
        road.sidewalk = r.uniform(2.5, 5.0);
        break;
      }
      case Area::kResidential:
        road.lanes = r.chance(0.8) ? 2 : 1;
        road.lane_width = road.lanes == 1 ? r.uniform(3.5, 4.5) : r.uniform(2.75, 3.25);
        two_way = road.lanes == 2;
        road.park_right = r.chance(0.7);
        road.park_left = r.chance(0.6);
        road.sidewalk = r.chance(0.85) ? r.uniform(1.5, 3.0) : 0.0;
        break;
      case Area::kRoad: {
        const double lanes[] = {0.5, 0.2, 0.3};
        road.lanes = 2 + static_cast<int>(r.pick(lanes));
        road.lane_width = r.uniform(3.25, 3.75);
        two_way = r.chance(0.7);
        road.sidewalk = 0.0;
        break;
      }
    }
    road.forward_lanes = two_way ? road.lanes - road.lanes / 2 : road.lanes;
    road.ego_lane = r.integer(0, road.forward_lanes - 1);
    road.lanes_right = road.lane_centre(0) - road.lane_width / 2;
    road.lanes_left = road.lane_centre(road.lanes - 1) + road.lane_width / 2;
    road.park_width = r.uniform(2.0, 2.4);
    const double shoulder = road.area == Area::kRoad ? r.uniform(0.3, 2.5) : 0.0;
    road.right = road.lanes_right - (road.park_right ? road.park_width : 0.0) - shoulder;
    road.left = road.lanes_left + (road.park_left ? road.park_width : 0.0) + shoulder;
    const double cross_chance[] = {0.4, 0.3, 0.1};
    road.cross = r.chance(cross_chance[static_cast<int>(road.area)]);
    road.cross_u = r.uniform(15.0, 60.0);
    road.cross_width = r.uniform(7.0, 12.0);

    GroundLook& look = world_.look;
    look.road = solid(r.uniform(0.24, 0.36), r.uniform(0.02, 0.06), 0.03);
    look.marking = solid(r.uniform(0.45, 0.7), 0.02, 0.03);
    look.kerb = solid(r.uniform(0.25, 0.4), 0.05, 0.05);
    look.sidewalk = solid(r.uniform(0.28, 0.42), 0.04, 0.03);
    const bool grass = road.area != Area::kCity || r.chance(0.3);
    look.terrain = grass ? solid(r.uniform(0.32, 0.52), 0.06, 0.05) : look.sidewalk;
    look.terrain_roughness = grass ? 0.04 : 0.0;
    look.sidewalk_width = road.sidewalk;
    for (int lane = 1; lane < road.lanes; ++lane) {
      const double line = road.lane_centre(lane) - road.lane_width / 2;
      if (two_way && lane == road.forward_lanes) {
        look.edge_lines.push_back(line);  // the centre line, solid
      } else {
        look.lane_lines.push_back(line);
      }
    }
    if (road.area == Area::kRoad || r.chance(0.4)) {
      look.edge_lines.push_back(road.lanes_right + 0.2);
      look.edge_lines.push_back(road.lanes_left - 0.2);
    }
    look.dash_period = r.uniform(8.0, 12.0);
    look.dash_length = r.uniform(2.0, 4.0);
    look.dash_phase = r.uniform(0.0, look.dash_period);
  }

  void plan_ground() {
    Random r(options_.seed ^ 0x5bd1e995ull, kStreetStream);
    SceneGround& g = world_.ground;
    g.z0 = -options_.sensor_height;
    g.slope_x = r.chance(0.7) ? r.uniform(-0.015, 0.015) : r.uniform(-0.04, 0.04);
    g.slope_y = r.uniform(-0.01, 0.01);
    for (auto& wave : g.waves) {
      const double length = r.uniform(25.0, 90.0), angle = r.uniform(-kPi, kPi);
      wave.amplitude = r.uniform(0.0, 0.2) * length / 90.0;
      wave.kx = 2.0 * kPi / length * std::cos(angle);
      wave.ky = 2.0 * kPi / length * std::sin(angle);
      wave.phase = r.uniform(-kPi, kPi);
    }
    g.road_cos = road_.c;
    g.road_sin = road_.s;
    g.road_right = road_.right;
    g.road_left = road_.left;
    if (road_.cross) {
      g.cross_near = road_.cross_u - road_.cross_width / 2;
      g.cross_far = road_.cross_u + road_.cross_width / 2;
    }
    g.kerb_height = road_.area == Area::kRoad && r.chance(0.7) ? 0.0 : r.uniform(0.1, 0.17);
    world_.gradient_bound = std::abs(g.slope_x) + std::abs(g.slope_y);
    for (const auto& wave : g.waves)
      world_.gradient_bound += wave.amplitude * std::sqrt(wave.kx * wave.kx + wave.ky * wave.ky);
  }

  // ---- Placing entities.

  Footprint footprint(double x, double y, double yaw, double l, double w, double z0,
                      double z1) const {
    return {x, y, l / 2, w / 2, std::cos(yaw), std::sin(yaw), z0, z1};
  }

  bool is_free(const Footprint& f, double margin) const {
    for (const Footprint& other : occupied_)
      if (overlap(f, other, margin)) return false;
    return true;
  }

  // A structure: its box (the bounds of its solids) joins the scene's structures.
  void finish_structure(EntityBuilder& b, const char* type) {
    Entity& e = b.finish();
    const double yaw = std::atan2(e.sin_yaw, e.cos_yaw);
    const double* lo = b.lo();
    const double* hi = b.hi();
    const double cx = (lo[0] + hi[0]) / 2, cy = (lo[1] + hi[1]) / 2;
    SceneObject box;
    box.type = type;
    box.x = static_cast<float>(e.x + e.cos_yaw * cx - e.sin_yaw * cy);
    box.y = static_cast<float>(e.y + e.sin_yaw * cx + e.cos_yaw * cy);
    box.z = static_cast<float>(e.z + (lo[2] + hi[2]) / 2);
    box.l = static_cast<float>(hi[0] - lo[0]);
    box.w = static_cast<float>(hi[1] - lo[1]);
    box.h = static_cast<float>(hi[2] - lo[2]);
    box.yaw = wrap_angle_float(yaw);
    world_.structures.push_back(box);
    occupied_.push_back(footprint(box.x, box.y, yaw, box.l, box.w, e.z + lo[2], e.z + hi[2]));
  }

  // How far a structure of this length reaches below the ground at its centre, so that it meets
  // the ground along its whole length.
  double sink(double length) const { return 0.2 + world_.gradient_bound * length / 2; }

  // Starts a structure at road coordinates (u, v), heading along the road plus `turn`.
  EntityBuilder structure_at(double u, double v, double turn) {
    double x, y;
    road_.to_lidar(u, v, x, y);
    return EntityBuilder(world_, x, y, world_.ground.height(x, y), road_.heading + turn, -1);
  }

  // ---- Structures along one side of the road (side -1: right, +1: left).

  void build_roadside(Random& r, int side) {
    const Road& road = road_;
    const double edge = side > 0 ? road.left : road.right;      // kerb line
    auto v_at = [&](double out) { return edge + side * out; };  // lateral of a distance beyond
    const double sidewalk = road.sidewalk;
    // Street lights and signs near the kerb.
    const double light_spacing = r.uniform(25.0, 45.0);
    for (double u = -90.0 + r.uniform(0.0, light_spacing); u < 130.0; u += light_spacing) {
      if (road.in_cross(u, 1.0) || (road.area == Area::kRoad && r.chance(0.4))) continue;
      street_light(r, u, v_at(road.area == Area::kRoad ? r.uniform(0.5, 2.0) : 0.45), side);
    }
    for (int i = r.integer(0, 3); i > 0; --i) {
      const double u = r.uniform(-60.0, 90.0);
      if (!road.in_cross(u, 1.0)) sign(r, u, v_at(r.uniform(0.3, 1.0)));
    }
    if (road.area == Area::kCity) {
      if (sidewalk >= 2.5 && r.chance(0.5)) street_trees(r, edge, side, sidewalk);
      city_blocks(r, v_at(sidewalk), side);
    } else if (road.area == Area::kResidential) {
      if (r.chance(0.4)) street_trees(r, edge, side, std::max(sidewalk, 1.2));
      houses(r, v_at(sidewalk), side);
    } else {
      countryside(r, edge, side);
    }
  }

  // Where the road bends or ends, 60-140 m ahead: buildings or trees across it.
  void street_end(Random& r) {
    const double chance[] = {0.7, 0.6, 0.3};
    if (!r.chance(chance[static_cast<int>(road_.area)])) return;
    const double u = r.uniform(60.0, 140.0);
    for (double v = r.uniform(-30.0, -15.0); v < 30.0; v += r.uniform(8.0, 20.0)) {
      if (road_.area == Area::kCity || r.chance(0.4)) {
        const double width = r.uniform(8.0, 20.0);
        EntityBuilder b = structure_at(u, v + width / 2, 0.0);
        b.box(-r.uniform(5.0, 10.0), 0.0, -width / 2, width / 2, -sink(width), r.uniform(5.0, 20.0),
              b.material(solid(r.uniform(0.15, 0.5), 0.1)));
        finish_structure(b, "Building");
        v += width;
      } else {
        tree(r, u + r.uniform(-5.0, 5.0), v, r.uniform(0.8, 1.4));
      }
    }
  }

  void street_light(Random& r, double u, double v, int side) {
    EntityBuilder b = structure_at(u, v, 0.0);
    const uint16_t metal = b.material(solid(r.uniform(0.2, 0.45), 0.1));
    const double height = r.uniform(6.0, 9.0), radius = r.uniform(0.07, 0.13);
    b.prism_z(0.0, 0.0, radius, 0.0, height, metal);
    if (r.chance(0.8)) {  // an arm over the road with the lamp at its end
      const double reach = r.uniform(1.0, 2.5);
      const double a[3] = {0.0, 0.0, height - 0.1}, e[3] = {0.0, -side * reach, height - 0.1};
      b.bar(a, e, 0.05, 0.05, metal);
      b.box(-0.25, 0.25, std::min(e[1], e[1] - side * 0.3), std::max(e[1], e[1] - side * 0.3),
            height - 0.3, height - 0.05, metal);
    }
    finish_structure(b, "Pole");
  }

  void sign(Random& r, double u, double v) {
    EntityBuilder b = structure_at(u, v, r.uniform(-0.3, 0.3));
    const uint16_t metal = b.material(solid(0.3, 0.1));
    const uint16_t plate = b.material(solid(r.uniform(0.75, 0.98), 0.0, 0.02));
    const double height = r.uniform(2.0, 2.8), size = r.uniform(0.5, 0.9);
    b.prism_z(0.0, 0.0, 0.035, 0.0, height, metal, 6);
    b.box(-0.04, 0.0, -size / 2, size / 2, height - 0.05, height - 0.05 + size, plate);
    finish_structure(b, "Pole");
  }

  void tree(Random& r, double u, double v, double scale) {
    const double trunk_height = r.uniform(1.3, 3.0) * scale, radius = r.uniform(0.1, 0.3) * scale;
    const double crown[3] = {r.uniform(1.2, 3.0) * scale, 0.0, r.uniform(1.2, 2.6) * scale};
    {
      EntityBuilder b = structure_at(u, v, 0.0);
      const uint16_t bark = b.material(solid(r.uniform(0.2, 0.45), 0.05));
      b.prism_z(0.0, 0.0, radius, 0.0, trunk_height + crown[2] * 0.5, bark);
      finish_structure(b, "Tree");
    }
    EntityBuilder b = structure_at(u, v, 0.0);
    Material leaves =
        special(MaterialKind::kFoliage, r.uniform(0.25, 0.55), 0.08, {r.uniform(0.2, 0.7)});
    const uint16_t foliage = b.material(leaves);
    const double radii[3] = {crown[0], crown[0] * r.uniform(0.8, 1.2), crown[2]};
    const double centre[3] = {0.0, 0.0, trunk_height + crown[2]};
    b.ellipsoid(centre, radii, foliage);
    finish_structure(b, "Vegetation");
  }

  void street_trees(Random& r, double edge, int side, double sidewalk) {
    const double spacing = r.uniform(7.0, 15.0);
    for (double u = -90.0 + r.uniform(0.0, spacing); u < 130.0; u += spacing * r.uniform(0.8, 1.2))
      if (!road_.in_cross(u, 3.0) && r.chance(0.85))
        tree(r, u, edge + side * std::min(1.0, sidewalk / 2), r.uniform(0.7, 1.0));
  }

  // A building: a box (with a gable roof for houses) whose faces have windows.
  void building(Random& r, double u, double v_front, int side, double length, double depth,
                double height, bool gable) {
    EntityBuilder b = structure_at(u, v_front + side * depth / 2, 0.0);
    const double pitch = r.uniform(2.5, 4.0), floor = r.uniform(2.8, 3.5);
    const uint16_t facade = b.material(
        special(MaterialKind::kFacade, r.uniform(0.12, 0.5), r.uniform(0.03, 0.2),
                {pitch, pitch * r.uniform(0.35, 0.65), floor, floor * r.uniform(0.35, 0.55),
                 r.uniform(0.8, 1.5), r.uniform(0.0, pitch)}));
    const double wall = gable ? height * r.uniform(0.6, 0.75) : height;
    b.box(-length / 2, length / 2, -depth / 2, depth / 2, -sink(std::hypot(length, depth)), wall,
          facade);
    if (gable) {  // ridge along the road
      const uint16_t roof = b.material(solid(r.uniform(0.1, 0.35), 0.1));
      const double lo[3] = {-length / 2, -depth / 2, wall}, hi[3] = {length / 2, depth / 2, height};
      const double rise = height - wall, half = depth / 2;
      b.convex({{0, rise, half, rise * half + half * wall, roof},
                {0, -rise, half, rise * half + half * wall, roof},
                {0, 0, -1, -wall, roof},
                {1, 0, 0, length / 2, roof},
                {-1, 0, 0, length / 2, roof}},
               lo, hi);
    }
    finish_structure(b, "Building");
  }

  void wall_or_fence(Random& r, double u0, double u1, double v) {
    const double length = u1 - u0;
    if (length < 1.0) return;
    EntityBuilder b = structure_at((u0 + u1) / 2, v, 0.0);
    const double kind = r.unit();
    if (kind < 0.4) {
      const double height = r.uniform(0.6, 2.5), thick = r.uniform(0.2, 0.4);
      b.box(-length / 2, length / 2, -thick / 2, thick / 2, -sink(length), height,
            b.material(solid(r.uniform(0.15, 0.45), 0.08)));
      finish_structure(b, "Wall");
    } else if (kind < 0.7) {
      const double height = r.uniform(1.0, 2.0);
      b.box(-length / 2, length / 2, -0.03, 0.03, -sink(length), height,
            b.material(
                special(MaterialKind::kMesh, r.uniform(0.2, 0.5), 0.1, {r.uniform(0.4, 0.85)})));
      finish_structure(b, "Fence");
    } else {
      const double height = r.uniform(0.7, 2.0), thick = r.uniform(0.6, 1.5);
      b.box(-length / 2, length / 2, -thick / 2, thick / 2, -sink(length), height,
            b.material(special(MaterialKind::kFoliage, r.uniform(0.25, 0.55), 0.08,
                               {r.uniform(0.15, 0.4)})));
      finish_structure(b, "Hedge");
    }
  }

  // City: a row of buildings at the back of the sidewalk, with gaps (alleys, lots).
  void city_blocks(Random& r, double frontage, int side) {
    for (double u = road_.skip_cross(-90.0 + r.uniform(0.0, 10.0)); u < 130.0;
         u = road_.skip_cross(u)) {
      const double gap_kind = r.unit();
      if (gap_kind < 0.15) {  // a car park off the street
        const double length = std::max(road_.fit_before_cross(u, r.uniform(15.0, 35.0)), 1.0);
        lots_.push_back({u, u + length, frontage, side});
        if (r.chance(0.5)) wall_or_fence(r, u, u + length, frontage + side * 0.3);
        u += length;
        continue;
      }
      if (gap_kind < 0.3) {
        u += r.uniform(3.0, 12.0);
        continue;
      }
      const double length = road_.fit_before_cross(u, r.uniform(8.0, 35.0));
      if (length > 4.0)
        building(r, u + length / 2, frontage + side * r.uniform(0.0, 1.5), side, length,
                 r.uniform(10.0, 20.0), r.uniform(6.0, 25.0), false);
      u += std::max(length, 1.0) + r.uniform(0.0, 1.0);
    }
  }

  // Residential: front yards, fences and hedges on the property line, houses, driveways.
  void houses(Random& r, double frontage, int side) {
    for (double u = road_.skip_cross(-90.0 + r.uniform(0.0, 8.0)); u < 130.0;
         u = road_.skip_cross(u)) {
      const double width = r.uniform(8.0, 14.0), yard = r.uniform(3.0, 10.0);
      const double driveway = r.uniform(3.0, 4.0);
      if (road_.fit_before_cross(u, width + driveway) < width + driveway) {
        u = road_.cross_end() + 0.5;
        continue;
      }
      if (r.chance(0.6)) wall_or_fence(r, u, u + width, frontage + side * 0.4);
      building(r, u + width / 2, frontage + side * yard, side, width, r.uniform(8.0, 12.0),
               r.uniform(5.0, 9.0), r.chance(0.7));
      if (r.chance(0.5))
        tree(r, u + r.uniform(0.0, width), frontage + side * r.uniform(1.5, yard),
             r.uniform(0.6, 1.0));
      driveways_.push_back({u + width, u + width + driveway, frontage, side});
      u += width + driveway;
    }
  }

  // Open road: bushes, trees and the odd guardrail or farm building.
  void countryside(Random& r, double edge, int side) {
    const double out = world_.ground.kerb_height > 0.0 ? 0.0 : r.uniform(0.5, 2.0);
    if (r.chance(0.4)) {  // a guardrail along the edge, in 8 m lengths on posts
      const Material steel = solid(r.uniform(0.3, 0.6), 0.2);
      for (double u = -86.0; u < 130.0; u += 8.0) {
        if (road_.in_cross(u, 4.0)) continue;
        EntityBuilder b = structure_at(u, edge + side * (out + 0.5), 0.0);
        const uint16_t m = b.material(steel);
        b.box(-4.0, 4.0, -0.05, 0.05, 0.5, 0.8, m);
        b.prism_z(0.0, side * 0.1, 0.06, -sink(0.2), 0.75, m, 4);
        finish_structure(b, "Wall");
      }
    }
    double u = -90.0;
    while (u < 130.0) {
      const double length = r.uniform(5.0, 30.0);
      if (r.chance(0.6)) {
        EntityBuilder b = structure_at(u + length / 2, 0.0, 0.0);
        const double near = out + r.uniform(1.5, 8.0), deep = r.uniform(1.5, 6.0);
        const double v0 = edge + side * near, v1 = edge + side * (near + deep);
        b.box(-length / 2, length / 2, std::min(v0, v1), std::max(v0, v1),
              -sink(std::hypot(length, std::max(v0, v1))), r.uniform(0.8, 3.0),
              b.material(special(MaterialKind::kFoliage, r.uniform(0.25, 0.55), 0.08,
                                 {r.uniform(0.15, 0.5)})));
        finish_structure(b, "Vegetation");
      }
      if (r.chance(0.5))
        tree(r, u + r.uniform(0.0, length), edge + side * (out + r.uniform(3.0, 15.0)),
             r.uniform(0.8, 1.3));
      u += length + r.uniform(0.0, 10.0);
    }
    if (r.chance(0.3))
      building(r, r.uniform(10.0, 60.0), edge + side * r.uniform(15.0, 35.0), side,
               r.uniform(8.0, 25.0), r.uniform(8.0, 15.0), r.uniform(4.0, 10.0), r.chance(0.5));
  }

  // ---- Labelled objects.

  // A labelled object at LiDAR (x, y) with heading yaw (LiDAR frame), if it fits. The caller
  // then builds its solids with the returned builder.
  bool claim(const char* type, double x, double y, double yaw, double l, double w, double h,
             double margin) {
    if (options_.objects_ahead ? x < 3.0 || x > 70.0 || std::abs(y) > 0.8 * x + 1.0
                               : std::hypot(x, y) > 75.0)
      return false;
    const double z = world_.ground.height(x, y);
    const Footprint f = footprint(x, y, yaw, l, w, z, z + h);
    if (!is_free(f, margin)) return false;
    SceneObject object;
    object.type = type;
    object.x = static_cast<float>(x);
    object.y = static_cast<float>(y);
    object.z = static_cast<float>(z + h / 2);
    object.l = static_cast<float>(l);
    object.w = static_cast<float>(w);
    object.h = static_cast<float>(h);
    object.yaw = wrap_angle_float(yaw);
    // Ahead: only what the camera sees, so that every object is labelled.
    if (options_.objects_ahead && !image_share(object, calib_, kSyntheticImageSize)) return false;
    occupied_.push_back(f);
    world_.objects.push_back(object);
    return true;
  }

  EntityBuilder labelled() {
    const SceneObject& o = world_.objects.back();
    return EntityBuilder(world_, o.x, o.y, o.z - o.h / 2, o.yaw,
                         static_cast<int>(world_.objects.size() - 1));
  }

  enum class Vehicle { kCar, kVan, kTruck };

  // KITTI-like sizes: cars l 3.2-4.9, w 1.5-1.9, h 1.3-1.8 (means 3.9, 1.63, 1.53).
  static void vehicle_size(Random& r, Vehicle kind, double& l, double& w, double& h) {
    switch (kind) {
      case Vehicle::kCar: {
        const double size = r.normal();
        l = std::clamp(3.9 + 0.35 * size + 0.12 * r.normal(), 3.2, 4.9);
        w = std::clamp(1.63 + 0.08 * size + 0.04 * r.normal(), 1.5, 1.9);
        h = std::clamp(1.5 + 0.11 * r.normal() + (r.chance(0.15) ? 0.2 : 0.0), 1.3, 1.8);
        break;
      }
      case Vehicle::kVan:
        l = r.uniform(4.3, 5.8);
        w = r.uniform(1.8, 2.1);
        h = r.uniform(1.85, 2.6);
        break;
      case Vehicle::kTruck:
        l = r.uniform(6.5, 12.0);
        w = r.uniform(2.3, 2.55);
        h = r.uniform(2.9, 3.8);
        break;
    }
  }

  static Vehicle vehicle_kind(Random& r, double van, double truck) {
    const double u = r.unit();
    return u < truck ? Vehicle::kTruck : u < truck + van ? Vehicle::kVan : Vehicle::kCar;
  }

  // Tries to put a vehicle at road (u, v) heading `turn` from the road. Returns its length (0 if
  // it did not fit).
  double vehicle(Random& r, Vehicle kind, double u, double v, double turn, double margin) {
    double l, w, h;
    vehicle_size(r, kind, l, w, h);
    double x, y;
    road_.to_lidar(u, v, x, y);
    const char* type = kind == Vehicle::kCar ? "Car" : kind == Vehicle::kVan ? "Van" : "Truck";
    // The shape is drawn whether or not it fits, so each slot uses the same draws.
    Random shape(r.integer(0, 1 << 30), kTrafficStream);
    if (!claim(type, x, y, road_.heading + turn, l, w, h, margin)) return 0.0;
    EntityBuilder b = labelled();
    if (kind == Vehicle::kTruck) {
      build_truck(b, shape, l, w, h);
    } else {
      build_car(b, shape, l, w, h, kind == Vehicle::kVan);
    }
    b.finish();
    return l;
  }

  void place_traffic(Random& r) {
    const Road& road = road_;
    const double truck_share = road.area == Area::kRoad ? 0.12 : 0.05;
    // Moving traffic in the lanes.
    const double lane_busy[] = {0.75, 0.5, 0.8};
    for (int lane = 0; lane < road.lanes; ++lane) {
      const bool forward = lane < road.forward_lanes;
      if (!r.chance(lane_busy[static_cast<int>(road.area)])) continue;
      const double mean_gap = r.uniform(8.0, 35.0);
      for (double u = -75.0 + r.uniform(0.0, mean_gap); u < 80.0;) {
        const Vehicle kind = vehicle_kind(r, 0.12, truck_share);
        const double v = road.lane_centre(lane) + r.uniform(-0.3, 0.3);
        const double turn =
            (forward ? 0.0 : kPi) +
            (r.chance(0.05) ? r.uniform(-0.15, 0.15) : r.normal(0.0, 0.015, -0.05, 0.05));
        const bool ego_lane = lane == road.ego_lane && u > -12.0 && u < 8.0;
        const double length = ego_lane ? 0.0 : vehicle(r, kind, u, v, turn, 0.5);
        u += std::max(length, 4.0) + mean_gap * (0.3 + 1.4 * r.unit());
      }
    }
    // Parked rows along the kerbs: tight gaps, so they hide each other.
    for (int side : {-1, 1}) {
      if (!(side < 0 ? road.park_right : road.park_left)) continue;
      const double centre =
          side < 0 ? road.lanes_right - road.park_width / 2 : road.lanes_left + road.park_width / 2;
      const double facing = side < 0 ? 0.0 : (r.chance(0.75) ? kPi : 0.0);
      const double busy = r.uniform(0.4, 0.9);
      for (double u = -70.0 + r.uniform(0.0, 6.0); u < 80.0;) {
        if (road.in_cross(u, 4.0) || !r.chance(busy)) {
          u += r.uniform(3.0, 12.0);
          continue;
        }
        const Vehicle kind = vehicle_kind(r, 0.14, 0.02);
        const double v = centre + side * r.uniform(-0.1, 0.25);
        const double turn = facing + r.normal(0.0, 0.02, -0.06, 0.06);
        const double length = vehicle(r, kind, u, v, turn, 0.3);
        u += std::max(length, 4.0) + r.uniform(0.5, 2.5);
      }
    }
    // Car parks and driveways: perpendicular rows and cars at any angle.
    for (const Strip& lot : lots_) {
      const double pitch = r.uniform(2.4, 3.0), busy = r.uniform(0.4, 0.9);
      const double row = lot.frontage + lot.side * r.uniform(3.0, 4.0);
      for (double u = lot.u0 + 1.5; u < lot.u1 - 1.5; u += pitch) {
        if (!r.chance(busy)) continue;
        const double turn =
            r.chance(0.85) ? (r.chance(0.5) ? 0.5 : -0.5) * kPi + r.normal(0.0, 0.05, -0.15, 0.15)
                           : r.uniform(-kPi, kPi);
        vehicle(r, vehicle_kind(r, 0.1, 0.0), u, row, turn, 0.3);
      }
      for (int i = r.integer(0, 2); i > 0; --i)
        vehicle(r, Vehicle::kCar, r.uniform(lot.u0, lot.u1),
                lot.frontage + lot.side * r.uniform(8.0, 14.0), r.uniform(-kPi, kPi), 0.5);
    }
    for (const Strip& drive : driveways_) {
      if (!r.chance(0.4)) continue;
      const double turn = (r.chance(0.5) ? 0.5 : -0.5) * kPi + r.normal(0.0, 0.06, -0.2, 0.2);
      vehicle(r, vehicle_kind(r, 0.15, 0.0), (drive.u0 + drive.u1) / 2,
              drive.frontage + drive.side * r.uniform(3.0, 6.0), turn, 0.3);
    }
    // The crossing road: traffic across, and now and then one turning at any angle.
    if (road.cross) {
      for (int i = r.integer(0, 3); i > 0; --i) {
        const bool left = r.chance(0.5);
        const double u = road.cross_u + (left ? 1.0 : -1.0) * road.cross_width / 4;
        vehicle(r, vehicle_kind(r, 0.12, truck_share), u, r.uniform(-45.0, 45.0),
                (left ? 0.5 : -0.5) * kPi + r.normal(0.0, 0.02, -0.05, 0.05), 0.5);
      }
      if (r.chance(0.4))
        vehicle(r, Vehicle::kCar, road.cross_u + r.uniform(-2.0, 2.0),
                r.uniform(road.lanes_right, road.lanes_left), r.uniform(-kPi, kPi), 0.5);
    }
    // A few clearly visible cars ahead, whatever the draws above gave.
    if (options_.objects_ahead) {
      for (int attempt = 0; attempt < 60 && clear_cars_ahead() < 3; ++attempt) {
        const int lane = r.integer(0, road.lanes - 1);
        const bool forward = lane < road.forward_lanes;
        vehicle(r, Vehicle::kCar, r.uniform(8.0, 40.0),
                road.lane_centre(lane) + r.uniform(-0.3, 0.3), forward ? 0.0 : kPi, 0.5);
      }
    }
  }

  int clear_cars_ahead() const {
    int count = 0;
    for (const SceneObject& o : world_.objects)
      count += o.type == "Car" && o.x > 6.0f && o.x < 45.0f && std::abs(o.y) < 0.6f * o.x;
    return count;
  }

  void place_people(Random& r) {
    const Road& road = road_;
    const int most[] = {10, 5, 1};
    const int pedestrians =
        r.integer(road.area == Area::kCity ? 2 : 0, most[static_cast<int>(road.area)]);
    for (int i = 0; i < pedestrians; ++i) {
      const int side = r.chance(0.5) ? 1 : -1;
      const double edge = side > 0 ? road.left : road.right;
      double u = r.uniform(-70.0, 75.0);
      double v = edge + side * r.uniform(0.4, std::max(road.sidewalk, 1.5) - 0.3);
      double turn = r.chance(0.7) ? (r.chance(0.5) ? 0.0 : kPi) + r.normal(0.0, 0.2, -0.6, 0.6)
                                  : r.uniform(-kPi, kPi);
      if (r.chance(0.1)) {  // crossing the road
        v = r.uniform(road.right + 0.5, road.left - 0.5);
        turn = (r.chance(0.5) ? 0.5 : -0.5) * kPi + r.normal(0.0, 0.15, -0.4, 0.4);
      }
      const int group = r.chance(0.3) ? r.integer(1, 3) : 0;
      for (int k = 0; k <= group; ++k)
        person(r, u + k * r.uniform(0.7, 1.5), v + r.uniform(-0.4, 0.4),
               turn + r.normal(0.0, 0.1, -0.3, 0.3));
    }
    const int cyclists_most[] = {3, 2, 1};
    for (int i = r.integer(0, cyclists_most[static_cast<int>(road.area)]); i > 0; --i) {
      const double u = r.uniform(-70.0, 75.0);
      const double where = r.unit();
      double v, turn;
      if (where < 0.55) {
        v = road.lanes_right + r.uniform(0.6, 1.2);
        turn = 0.0;
      } else if (where < 0.8) {
        v = road.lanes_left - r.uniform(0.6, 1.2);
        turn = kPi;
      } else {
        const int side = r.chance(0.5) ? 1 : -1;
        v = (side > 0 ? road.left : road.right) + side * r.uniform(0.5, 1.5);
        turn = r.chance(0.5) ? 0.0 : kPi;
      }
      if (r.chance(0.1)) turn = r.uniform(-kPi, kPi);
      cyclist(r, u, v, turn + r.normal(0.0, 0.04, -0.1, 0.1));
    }
  }

  // ---- Shapes. Frames: origin at the bottom centre of the labelled box, x along its length.

  // A car or van: a hull in four convex pieces around the wheel arches (profile with bumpers
  // and bonnet, bulging sides, rounded plan corners), a cabin narrower than the hull with glass
  // all round, four wheels.
  void build_car(EntityBuilder& b, Random& r, double l, double w, double h, bool van) {
    const double hl = l / 2, hw = w / 2;
    const double clearance = van ? r.uniform(0.17, 0.24) : r.uniform(0.12, 0.2);
    const double wheel =
        std::clamp((van ? 0.34 : 0.30) + 0.06 * (h - 1.5) + r.uniform(-0.02, 0.02), 0.27, 0.38);
    const double wheelbase = l * (van ? r.uniform(0.55, 0.62) : r.uniform(0.57, 0.63));
    const double x_front = std::min(wheelbase / 2 + 0.05, hl - wheel - 0.3);
    const double x_rear = std::max(-wheelbase / 2 + 0.05, -hl + wheel + 0.3);
    double belt = h * (van ? r.uniform(0.42, 0.5) : r.uniform(0.52, 0.6));
    belt = std::clamp(belt, 2 * wheel + 0.12, h - 0.38);
    const double arch = std::min(2 * wheel + 0.05, belt - 0.07);

    // Colours: dark paint returns little (KITTI's car points are half zeros), light paint more.
    const double tone = r.unit();
    const double paint_albedo = tone < 0.35   ? r.uniform(0.05, 0.15)
                                : tone < 0.75 ? r.uniform(0.15, 0.3)
                                              : r.uniform(0.3, 0.5);
    const double zero = tone < 0.35   ? r.uniform(0.5, 0.8)
                        : tone < 0.75 ? r.uniform(0.3, 0.55)
                                      : r.uniform(0.15, 0.35);
    const uint16_t paint = b.material(solid(paint_albedo, zero, 0.15));
    const uint16_t front = b.material(
        special(MaterialKind::kVehicleFront, paint_albedo, zero,
                {0.26, clearance + 0.2, clearance + 0.32, hw - 0.45, belt - 0.22, belt - 0.06}));
    const uint16_t rear =
        b.material(special(MaterialKind::kVehicleRear, paint_albedo, zero,
                           {0.26, belt - 0.36, belt - 0.24, hw - 0.38, belt - 0.28, belt - 0.05}));
    const double drop = r.uniform(0.35, 0.6), weak = r.uniform(0.15, 0.3);
    const uint16_t glass = b.material(special(MaterialKind::kGlass, 0.03, 0.3, {drop, weak}));
    const uint16_t tyre = b.material(solid(0.06, 0.5, 0.1));

    // The hull's side profile, counter-clockwise in (x, z).
    const double profile[8][2] = {{hl - 0.3, clearance},   {hl, clearance + 0.22},
                                  {hl - 0.08, belt - 0.1}, {hl - 0.35, belt},
                                  {-hl + 0.3, belt},       {-hl + 0.03, belt - 0.12},
                                  {-hl, clearance + 0.28}, {-hl + 0.25, clearance}};
    std::vector<Plane> hull;
    for (int i = 0; i < 8; ++i) {
      const double* a = profile[i];
      const double* e = profile[(i + 1) % 8];
      const double nx = e[1] - a[1], nz = -(e[0] - a[0]);
      const double norm = std::hypot(nx, nz);
      const uint16_t m = nx / norm > 0.6 ? front : nx / norm < -0.6 ? rear : paint;
      hull.push_back({nx, 0.0, nz, nx * a[0] + nz * a[1], m});
    }
    // Sides bulging out at 55 % of the hull's height.
    const double z_max = clearance + 0.55 * (belt - clearance);
    for (int sign : {-1, 1}) {
      const double k_low = 0.07 / (z_max - clearance), k_high = 0.05 / (belt - z_max);
      hull.push_back({0.0, sign * 1.0, -k_low, hw - 0.07 - k_low * clearance, paint});
      hull.push_back({0.0, sign * 1.0, k_high, hw + k_high * z_max, paint});
    }
    // Rounded corners in plan.
    const double cut_front = r.uniform(0.25, 0.4), cut_rear = r.uniform(0.2, 0.35);
    for (int sx : {-1, 1})
      for (int sy : {-1, 1}) {
        const double cut = sx > 0 ? cut_front : cut_rear;
        hull.push_back({sx * 1.0, sy * 1.0, 0.0, hl + hw - cut, sx > 0 ? front : rear});
      }
    auto piece = [&](std::initializer_list<Plane> extra, double x0, double x1, double z0,
                     double z1) {
      std::vector<Plane> planes = hull;
      planes.insert(planes.end(), extra);
      const double lo[3] = {x0, -hw, z0}, hi[3] = {x1, hw, z1};
      b.convex(std::move(planes), lo, hi);
    };
    const double gap = 0.07;
    piece({{0, 0, -1, -arch, paint}}, -hl, hl, arch, belt);
    piece({{0, 0, 1, arch, paint},
           {1, 0, 0, x_front - wheel - gap, paint},
           {-1, 0, 0, -(x_rear + wheel + gap), paint}},
          x_rear + wheel + gap, x_front - wheel - gap, clearance, arch);
    piece({{0, 0, 1, arch, paint}, {-1, 0, 0, -(x_front + wheel + gap), paint}},
          x_front + wheel + gap, hl, clearance, arch);
    piece({{0, 0, 1, arch, paint}, {1, 0, 0, x_rear - wheel - gap, paint}}, -hl,
          x_rear - wheel - gap, clearance, arch);
    for (double x : {x_front, x_rear})
      for (int sign : {-1, 1}) {
        const double outer = hw - 0.05, inner = outer - 0.21;
        b.prism_y(x, wheel, wheel, sign > 0 ? inner : -outer, sign > 0 ? outer : -inner, tyre);
      }

    // The cabin (greenhouse): windscreen, roof, rear window, tapering glass sides.
    const double top = h;
    const double bonnet = l * (van ? r.uniform(0.08, 0.14) : r.uniform(0.24, 0.3));
    const double x_screen = hl - bonnet;
    double rake_front = van ? r.uniform(0.3, 0.65) : r.uniform(1.1, 1.6);
    const bool sedan = !van && r.chance(0.5);
    const double trunk = van ? 0.03 : l * (sedan ? r.uniform(0.16, 0.22) : r.uniform(0.05, 0.1));
    const double x_back = -hl + trunk;
    double rake_rear = van     ? r.uniform(0.0, 0.08)
                       : sedan ? r.uniform(1.0, 1.5)
                               : r.uniform(0.25, 0.6);
    const double rise = top - belt;
    const double room = (x_screen - x_back) - 0.6;  // roof at least 0.6 m long
    if ((rake_front + rake_rear) * rise > room) {
      const double scale = room / ((rake_front + rake_rear) * rise);
      rake_front *= scale;
      rake_rear *= scale;
    }
    const double x_roof_front = x_screen - rake_front * rise,
                 x_roof_back = x_back + rake_rear * rise;
    const double taper = van ? r.uniform(0.05, 0.1) : r.uniform(0.15, 0.25);
    const double pillar = 0.5 * (x_screen + x_back) + r.uniform(-0.1, 0.2);
    const double glass_from = van && r.chance(0.5) ? x_screen - 1.1 : -hl - 1.0;
    const uint16_t side = b.material(
        special(MaterialKind::kCabinSide, paint_albedo, zero, {pillar, glass_from, drop, weak}));
    std::vector<Plane> cabin;
    const double cab[4][2] = {
        {x_screen, belt}, {x_roof_front, top}, {x_roof_back, top}, {x_back, belt}};
    const uint16_t cab_material[4] = {glass, paint, glass, paint};
    for (int i = 0; i < 4; ++i) {
      const double* a = cab[i];
      const double* e = cab[(i + 1) % 4];
      const double nx = e[1] - a[1], nz = -(e[0] - a[0]);
      cabin.push_back({nx, 0.0, nz, nx * a[0] + nz * a[1], cab_material[i]});
    }
    // Rounded roof edges.
    for (int corner : {1, 2}) {
      const Plane& p = cabin[static_cast<size_t>(corner - 1)];
      const Plane& q = cabin[static_cast<size_t>(corner)];
      const double pn = std::hypot(p.nx, p.nz), qn = std::hypot(q.nx, q.nz);
      const double nx = p.nx / pn + q.nx / qn, nz = p.nz / pn + q.nz / qn;
      const double* c = cab[corner];
      const double norm = std::hypot(nx, nz);
      cabin.push_back({nx, 0.0, nz, nx * c[0] + nz * c[1] - 0.07 * norm, paint});
    }
    const double k_side = (taper - 0.06) / rise;
    for (int sign : {-1, 1})
      cabin.push_back({0.0, sign * 1.0, k_side, hw - 0.06 + k_side * belt, side});
    const double lo[3] = {x_back, -hw, belt}, hi[3] = {x_screen, hw, top};
    b.convex(std::move(cabin), lo, hi);
  }

  // A truck: cab with a big windscreen, a cargo box, a chassis, two or three axles.
  void build_truck(EntityBuilder& b, Random& r, double l, double w, double h) {
    const double hl = l / 2, hw = w / 2;
    const double albedo = r.uniform(0.15, 0.55);
    const uint16_t paint = b.material(solid(albedo, r.uniform(0.1, 0.4), 0.1));
    const uint16_t front = b.material(
        special(MaterialKind::kVehicleFront, albedo, 0.2, {0.26, 0.55, 0.67, hw - 0.4, 0.7, 0.9}));
    const uint16_t glass =
        b.material(special(MaterialKind::kGlass, 0.03, 0.3, {r.uniform(0.3, 0.6), 0.2}));
    const uint16_t dark = b.material(solid(0.08, 0.5, 0.1));
    const double cab = r.uniform(1.9, 2.4), cab_top = std::min(h, r.uniform(2.7, 3.2));
    const double screen = std::max(1.5, cab_top - 1.1);
    const double lo_cab[3] = {hl - cab, -hw, 0.45}, hi_cab[3] = {hl, hw, cab_top};
    b.convex({{1, 0, 0, hl, front},
              {1, 0, 0.2 / (cab_top - screen), hl + 0.2 / (cab_top - screen) * screen, glass},
              {0, 0, 1, cab_top, paint},
              {-1, 0, 0, -(hl - cab), paint},
              {0, 1, 0, hw, paint},
              {0, -1, 0, hw, paint},
              {0, 0, -1, -0.45, dark}},
             lo_cab, hi_cab);
    const double cargo_bottom = r.uniform(1.0, 1.3);
    b.box(-hl, hl - cab - 0.25, -hw, hw, cargo_bottom, h, paint);
    b.box(-hl + 0.3, hl - 0.3, -hw + 0.35, hw - 0.35, 0.55, cargo_bottom, dark);
    const double wheel = r.uniform(0.46, 0.52);
    std::vector<double> axles = {hl - cab / 2, -hl + 1.4};
    if (l > 8.5) axles.push_back(-hl + 2.75);
    for (double x : axles)
      for (int sign : {-1, 1}) {
        const double outer = hw - 0.05, inner = outer - 0.3;
        b.prism_y(x, wheel, wheel, sign > 0 ? inner : -outer, sign > 0 ? outer : -inner, dark);
      }
  }

  // A walking or standing person: legs, torso, arms, head.
  void person(Random& r, double u, double v, double turn) {
    const bool walking = r.chance(0.75);
    const double h = r.normal(1.74, 0.1, 1.45, 1.95);
    const double w = r.uniform(0.5, 0.72);
    const double l = walking ? r.uniform(0.6, 1.0) : r.uniform(0.45, 0.65);
    double x, y;
    road_.to_lidar(u, v, x, y);
    Random shape(r.integer(0, 1 << 30), kPeopleStream);
    if (!claim("Pedestrian", x, y, road_.heading + turn, l, w, h, 0.25)) return;
    EntityBuilder b = labelled();
    const uint16_t cloth = b.material(solid(r.uniform(0.1, 0.55), r.uniform(0.02, 0.1), 0.05));
    const uint16_t legs = b.material(solid(shape.uniform(0.08, 0.45), 0.05, 0.05));
    const uint16_t skin = b.material(solid(shape.uniform(0.25, 0.5), 0.03, 0.05));
    const double hip = h * shape.uniform(0.46, 0.5), shoulder = h * 0.81;
    const double half_y = std::clamp(w / 2 - 0.11, 0.14, 0.24);
    const double stride = std::clamp(l - 0.16, 0.0, 0.7) / 2;
    const double leg = shape.uniform(0.06, 0.08);
    for (int sign : {-1, 1}) {
      const double top[3] = {0.0, sign * 0.09, hip}, foot[3] = {sign * stride, sign * 0.1, leg};
      b.bar(top, foot, leg, leg, legs);
    }
    const double half_x = shape.uniform(0.09, 0.13);
    b.box(-half_x, half_x, -half_y, half_y, hip - 0.03, shoulder, cloth);
    const double swing = std::min(stride, l / 2 - 0.06);
    for (int sign : {-1, 1}) {
      const double a[3] = {0.0, sign * (half_y + 0.05), shoulder - 0.04};
      const double e[3] = {-sign * swing * 0.7, sign * (half_y + 0.06), hip - 0.02};
      b.bar(a, e, 0.045, 0.045, cloth);
    }
    const double head[3] = {0.02, 0.0, h - 0.115}, radii[3] = {0.1, 0.085, 0.115};
    b.ellipsoid(head, radii, skin);
    b.finish();
  }

  // A cyclist: spoked wheels (mostly see-through), frame, handlebar, and a rider leaning on it.
  void cyclist(Random& r, double u, double v, double turn) {
    const double l = r.normal(1.76, 0.1, 1.5, 1.95), w = r.uniform(0.5, 0.8);
    const double h = r.normal(1.73, 0.08, 1.55, 1.92);
    double x, y;
    road_.to_lidar(u, v, x, y);
    Random shape(r.integer(0, 1 << 30), kPeopleStream);
    if (!claim("Cyclist", x, y, road_.heading + turn, l, w, h, 0.3)) return;
    EntityBuilder b = labelled();
    const uint16_t spokes = b.material(special(MaterialKind::kMesh, 0.2, 0.3, {0.75}));
    const uint16_t frame = b.material(solid(shape.uniform(0.15, 0.6), 0.1, 0.05));
    const uint16_t cloth = b.material(solid(shape.uniform(0.1, 0.55), 0.05, 0.05));
    const uint16_t skin = b.material(solid(0.35, 0.03, 0.05));
    const double wheel = std::min(0.35, l * 0.2), axle = l / 2 - wheel;
    for (double xa : {-axle, axle}) b.prism_y(xa, wheel, wheel, -0.025, 0.025, spokes, 12);
    const double seat[3] = {-0.15, 0.0, wheel + 0.55}, crank[3] = {0.0, 0.0, wheel};
    const double rear_axle[3] = {-axle, 0.0, wheel}, head_tube[3] = {axle - 0.12, 0.0, wheel + 0.6};
    const double front_axle[3] = {axle, 0.0, wheel};
    b.bar(rear_axle, seat, 0.02, 0.02, frame);
    b.bar(seat, head_tube, 0.02, 0.02, frame);
    b.bar(crank, head_tube, 0.025, 0.025, frame);
    b.bar(head_tube, front_axle, 0.02, 0.02, frame);
    const double bar_z = std::min(h * 0.62, wheel + 0.75);
    const double grip_l[3] = {axle - 0.18, w / 2 - 0.03, bar_z},
                 grip_r[3] = {axle - 0.18, -w / 2 + 0.03, bar_z};
    b.bar(grip_l, grip_r, 0.02, 0.02, frame);
    // The rider.
    const double hip[3] = {-0.15, 0.0, seat[2] + 0.08};
    const double neck[3] = {0.12, 0.0, h - 0.27};
    b.bar(hip, neck, 0.18, 0.11, cloth);
    for (int sign : {-1, 1}) {
      const double knee[3] = {0.12, sign * 0.12, hip[2] - 0.2};
      const double pedal[3] = {sign * 0.12, sign * 0.13, wheel - 0.1};
      const double thigh[3] = {hip[0], sign * 0.1, hip[2]};
      b.bar(thigh, knee, 0.07, 0.07, cloth);
      b.bar(knee, pedal, 0.055, 0.055, cloth);
      const double shoulder[3] = {neck[0] - 0.02, sign * 0.18, neck[2] - 0.02};
      const double hand[3] = {grip_l[0], sign * (w / 2 - 0.08), bar_z + 0.03};
      b.bar(shoulder, hand, 0.04, 0.04, cloth);
    }
    const double head[3] = {0.2, 0.0, h - 0.115}, radii[3] = {0.11, 0.09, 0.115};
    b.ellipsoid(head, radii, skin);
    b.finish();
  }

  struct Strip {
    double u0, u1, frontage;
    int side;
  };

  const SceneOptions& options_;
  const kitti::Calib calib_ = synthetic_calib();
  World world_;
  Road road_;
  std::vector<Footprint> occupied_;
  std::vector<Strip> lots_, driveways_;
};

}  // namespace

World build_street(const SceneOptions& options) { return Layout(options).build(); }

}  // namespace cn3d::synth
