// The street style's world, internal to host/synth: surfaces (materials), convex solids and
// ellipsoids grouped into entities (one per labelled object or structure, each in its own
// frame), the ground, and the ray tests the scanner (scene.cpp) runs against them. street.cpp
// builds it.
#pragma once

#include <cstdint>
#include <vector>

#include "host/synth/scene.h"
#include "host/util/rng.h"

namespace cn3d::synth {

enum class MaterialKind : uint8_t {
  kSolid,
  kGlass,         // p: drop share, weak-return share (the rest return from behind the glass)
  kFoliage,       // a volume; p[0]: mean free path (m) of a ray inside it
  kMesh,          // p[0]: share of rays that pass through (fences, spoked wheels)
  kVehicleFront,  // p: plate half-width, plate z0, z1, lamp inner |y|, lamp z0, z1
  kVehicleRear,   // the same for the rear face
  kCabinSide,     // glass but for a pillar: p[0] pillar x, p[1] glass only ahead of this x,
                  // p[2], p[3] the glass's drop and weak shares
  kFacade,        // windows: p column pitch, window width, floor pitch, window height,
                  // lowest window z, phase
};

struct Material {
  MaterialKind kind = MaterialKind::kSolid;
  float albedo = 0.3f;       // reflectance at normal incidence
  float zero_share = 0.05f;  // share of returns reported as 0
  float grazing = 0.1f;      // incidence cosine below which returns fade to 0 (specularity)
  float p[6] = {};
};

// A solid's face: inside is n·p <= d, in the entity's frame.
struct Plane {
  double nx, ny, nz, d;
  uint16_t material;
};

struct Primitive {
  enum class Kind : uint8_t { kConvex, kEllipsoid } kind = Kind::kConvex;
  double lo[3], hi[3];       // bounds in the entity's frame
  uint32_t first_plane = 0;  // kConvex: planes [first_plane, first_plane + plane_count)
  uint32_t plane_count = 0;
  double centre[3] = {}, radii[3] = {};  // kEllipsoid
  uint16_t material = 0;                 // kEllipsoid
};

struct Entity {
  double x = 0, y = 0, z = 0, cos_yaw = 1, sin_yaw = 0;  // frame: origin on the ground, x ahead
  uint32_t first_primitive = 0, primitive_count = 0;
  double centre[3] = {}, radius = 0;  // bounding sphere, LiDAR frame
  int label = -1;                     // index into World::objects, -1 for structures
};

struct GroundLook {
  Material road, marking, kerb, sidewalk, terrain;
  double sidewalk_width = 0.0;     // off-road ground within this of the road is sidewalk
  std::vector<double> lane_lines;  // lateral positions of dashed lane lines
  std::vector<double> edge_lines;  // lateral positions of solid edge lines
  double dash_period = 10.0, dash_length = 3.0, dash_phase = 0.0;
  double terrain_roughness = 0.0;  // extra range noise on terrain (m)
};

struct World {
  SceneGround ground;
  GroundLook look;
  double gradient_bound = 0.0;  // of ground.road_height, for the ground tracer
  std::vector<Material> materials;
  std::vector<Plane> planes;
  std::vector<Primitive> primitives;
  std::vector<Entity> entities;
  std::vector<SceneObject> objects;
  std::vector<SceneObject> structures;
};

// Adds one entity to a world: solids in a frame standing on the ground at (x, y, z) with
// heading yaw, x ahead, y left, z up. finish() computes the bounding sphere.
class EntityBuilder {
 public:
  EntityBuilder(World& world, double x, double y, double z, double yaw, int label);
  uint16_t material(const Material& material);
  // A convex solid: the planes' normals need not be unit; lo/hi must hold the solid.
  void convex(std::vector<Plane> planes, const double lo[3], const double hi[3]);
  void box(double x0, double x1, double y0, double y1, double z0, double z1, uint16_t material);
  // A bar of rectangular section from a to b: half sizes across, along the horizontal normal to
  // it (half_side) and the third axis (half_up).
  void bar(const double a[3], const double b[3], double half_side, double half_up,
           uint16_t material);
  // Regular prisms: vertical (poles, trunks) and along y (wheels).
  void prism_z(double x, double y, double radius, double z0, double z1, uint16_t material,
               int sides = 8);
  void prism_y(double x, double z, double radius, double y0, double y1, uint16_t material,
               int sides = 10);
  void ellipsoid(const double centre[3], const double radii[3], uint16_t material);
  // The bounds of everything added so far, in the entity's frame.
  const double* lo() const { return lo_; }
  const double* hi() const { return hi_; }
  Entity& finish();

 private:
  World& world_;
  size_t entity_;
  double lo_[3], hi_[3];
};

// Builds the world of a street scene from the options' seed (and objects_ahead).
World build_street(const SceneOptions& options);

// A ray from the sensor (origin) along the unit direction d.
struct Ray {
  double dx, dy, dz;
};

// The nearest surface an entity offers a ray: distance, where the solid ends behind it (for
// returns from behind glass), incidence cosine, material, hit point and surface normal in the
// entity's frame.
struct Hit {
  double t = 0.0, t_exit = 0.0, cosine = 1.0;
  uint16_t material = 0;
  double local[3] = {}, normal[3] = {};
  bool found = false;
};

// The entity's nearest surface along the ray (porous materials draw from `rng`).
Hit intersect(const World& world, const Entity& entity, const Ray& ray, SplitMix64& rng);

}  // namespace cn3d::synth
