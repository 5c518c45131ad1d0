#include "host/synth/world.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace cn3d::synth {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Entry and exit distances of the ray o + t d through an axis-aligned box; false if it misses.
bool slab(const double lo[3], const double hi[3], const double o[3], const double d[3], double& t0,
          double& t1) {
  t0 = 0.0;
  t1 = kInf;
  for (int a = 0; a < 3; ++a) {
    if (d[a] == 0.0) {
      if (o[a] < lo[a] || o[a] > hi[a]) return false;
      continue;
    }
    double near = (lo[a] - o[a]) / d[a], far = (hi[a] - o[a]) / d[a];
    if (near > far) std::swap(near, far);
    t0 = std::max(t0, near);
    t1 = std::min(t1, far);
    if (t0 > t1) return false;
  }
  return true;
}

void grow(double lo[3], double hi[3], const double plo[3], const double phi[3]) {
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::min(lo[a], plo[a]);
    hi[a] = std::max(hi[a], phi[a]);
  }
}

}  // namespace

EntityBuilder::EntityBuilder(World& world, double x, double y, double z, double yaw, int label)
    : world_(world), entity_(world.entities.size()) {
  Entity entity;
  entity.x = x;
  entity.y = y;
  entity.z = z;
  entity.cos_yaw = std::cos(yaw);
  entity.sin_yaw = std::sin(yaw);
  entity.first_primitive = static_cast<uint32_t>(world.primitives.size());
  entity.label = label;
  world.entities.push_back(entity);
  for (int a = 0; a < 3; ++a) {
    lo_[a] = kInf;
    hi_[a] = -kInf;
  }
}

uint16_t EntityBuilder::material(const Material& material) {
  world_.materials.push_back(material);
  return static_cast<uint16_t>(world_.materials.size() - 1);
}

void EntityBuilder::convex(std::vector<Plane> planes, const double lo[3], const double hi[3]) {
  Primitive primitive;
  primitive.kind = Primitive::Kind::kConvex;
  primitive.first_plane = static_cast<uint32_t>(world_.planes.size());
  primitive.plane_count = static_cast<uint32_t>(planes.size());
  for (Plane plane : planes) {
    const double norm = std::sqrt(plane.nx * plane.nx + plane.ny * plane.ny + plane.nz * plane.nz);
    plane.nx /= norm;
    plane.ny /= norm;
    plane.nz /= norm;
    plane.d /= norm;
    world_.planes.push_back(plane);
  }
  std::copy(lo, lo + 3, primitive.lo);
  std::copy(hi, hi + 3, primitive.hi);
  grow(lo_, hi_, lo, hi);
  world_.primitives.push_back(primitive);
  ++world_.entities[entity_].primitive_count;
}

void EntityBuilder::box(double x0, double x1, double y0, double y1, double z0, double z1,
                        uint16_t material) {
  const double lo[3] = {x0, y0, z0}, hi[3] = {x1, y1, z1};
  convex({{1, 0, 0, x1, material},
          {-1, 0, 0, -x0, material},
          {0, 1, 0, y1, material},
          {0, -1, 0, -y0, material},
          {0, 0, 1, z1, material},
          {0, 0, -1, -z0, material}},
         lo, hi);
}

void EntityBuilder::bar(const double a[3], const double b[3], double half_side, double half_up,
                        uint16_t material) {
  double along[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  const double length = std::sqrt(along[0] * along[0] + along[1] * along[1] + along[2] * along[2]);
  for (double& v : along) v /= length;
  // The side axis: horizontal and normal to the bar (y for a bar in the x-z plane).
  double side[3] = {-along[1], along[0], 0.0};
  double side_norm = std::sqrt(side[0] * side[0] + side[1] * side[1]);
  if (side_norm < 1e-9) {  // a vertical bar
    side[0] = 0.0;
    side[1] = 1.0;
    side_norm = 1.0;
  }
  side[0] /= side_norm;
  side[1] /= side_norm;
  const double up[3] = {along[1] * side[2] - along[2] * side[1],
                        along[2] * side[0] - along[0] * side[2],
                        along[0] * side[1] - along[1] * side[0]};
  const double mid[3] = {(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2};
  auto dot = [](const double* u, const double* v) {
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
  };
  const double axes[3][3] = {
      {along[0], along[1], along[2]}, {side[0], side[1], side[2]}, {up[0], up[1], up[2]}};
  const double half[3] = {length / 2, half_side, half_up};
  std::vector<Plane> planes;
  double lo[3] = {kInf, kInf, kInf}, hi[3] = {-kInf, -kInf, -kInf};
  for (int k = 0; k < 3; ++k) {
    const double* n = axes[k];
    const double centre = dot(n, mid);
    planes.push_back({n[0], n[1], n[2], centre + half[k], material});
    planes.push_back({-n[0], -n[1], -n[2], -(centre - half[k]), material});
  }
  for (int corner = 0; corner < 8; ++corner) {
    double p[3] = {mid[0], mid[1], mid[2]};
    for (int k = 0; k < 3; ++k) {
      const double sign = (corner >> k & 1) ? 1.0 : -1.0;
      for (int c = 0; c < 3; ++c) p[c] += sign * half[k] * axes[k][c];
    }
    grow(lo, hi, p, p);
  }
  convex(std::move(planes), lo, hi);
}

void EntityBuilder::prism_z(double x, double y, double radius, double z0, double z1,
                            uint16_t material, int sides) {
  std::vector<Plane> planes;
  for (int i = 0; i < sides; ++i) {
    const double angle = 2.0 * std::numbers::pi * i / sides;
    const double nx = std::cos(angle), ny = std::sin(angle);
    planes.push_back({nx, ny, 0.0, nx * x + ny * y + radius, material});
  }
  planes.push_back({0, 0, 1, z1, material});
  planes.push_back({0, 0, -1, -z0, material});
  const double lo[3] = {x - radius, y - radius, z0}, hi[3] = {x + radius, y + radius, z1};
  convex(std::move(planes), lo, hi);
}

void EntityBuilder::prism_y(double x, double z, double radius, double y0, double y1,
                            uint16_t material, int sides) {
  std::vector<Plane> planes;
  for (int i = 0; i < sides; ++i) {
    const double angle = 2.0 * std::numbers::pi * (i + 0.5) / sides;
    const double nx = std::cos(angle), nz = std::sin(angle);
    planes.push_back({nx, 0.0, nz, nx * x + nz * z + radius, material});
  }
  planes.push_back({0, 1, 0, y1, material});
  planes.push_back({0, -1, 0, -y0, material});
  const double lo[3] = {x - radius, y0, z - radius}, hi[3] = {x + radius, y1, z + radius};
  convex(std::move(planes), lo, hi);
}

void EntityBuilder::ellipsoid(const double centre[3], const double radii[3], uint16_t material) {
  Primitive primitive;
  primitive.kind = Primitive::Kind::kEllipsoid;
  for (int a = 0; a < 3; ++a) {
    primitive.centre[a] = centre[a];
    primitive.radii[a] = radii[a];
    primitive.lo[a] = centre[a] - radii[a];
    primitive.hi[a] = centre[a] + radii[a];
  }
  primitive.material = material;
  grow(lo_, hi_, primitive.lo, primitive.hi);
  world_.primitives.push_back(primitive);
  ++world_.entities[entity_].primitive_count;
}

Entity& EntityBuilder::finish() {
  Entity& entity = world_.entities[entity_];
  const double cx = (lo_[0] + hi_[0]) / 2, cy = (lo_[1] + hi_[1]) / 2, cz = (lo_[2] + hi_[2]) / 2;
  entity.centre[0] = entity.x + entity.cos_yaw * cx - entity.sin_yaw * cy;
  entity.centre[1] = entity.y + entity.sin_yaw * cx + entity.cos_yaw * cy;
  entity.centre[2] = entity.z + cz;
  const double ex = hi_[0] - lo_[0], ey = hi_[1] - lo_[1], ez = hi_[2] - lo_[2];
  entity.radius = 0.5 * std::sqrt(ex * ex + ey * ey + ez * ez);
  return entity;
}

Hit intersect(const World& world, const Entity& entity, const Ray& ray, SplitMix64& rng) {
  // The sensor (the origin) and the direction in the entity's frame.
  const double px = -entity.x, py = -entity.y;
  const double o[3] = {entity.cos_yaw * px + entity.sin_yaw * py,
                       -entity.sin_yaw * px + entity.cos_yaw * py, -entity.z};
  const double d[3] = {entity.cos_yaw * ray.dx + entity.sin_yaw * ray.dy,
                       -entity.sin_yaw * ray.dx + entity.cos_yaw * ray.dy, ray.dz};
  Hit best;
  best.t = kInf;
  for (uint32_t i = 0; i < entity.primitive_count; ++i) {
    const Primitive& primitive = world.primitives[entity.first_primitive + i];
    double t0, t1;
    if (!slab(primitive.lo, primitive.hi, o, d, t0, t1) || t0 >= best.t) continue;
    double t_in = 0.0, t_out = kInf, normal[3] = {0, 0, 0};
    uint16_t material = primitive.material;
    if (primitive.kind == Primitive::Kind::kConvex) {
      const Plane* entering = nullptr;
      bool inside = true;
      for (uint32_t k = 0; k < primitive.plane_count && inside; ++k) {
        const Plane& plane = world.planes[primitive.first_plane + k];
        const double denom = plane.nx * d[0] + plane.ny * d[1] + plane.nz * d[2];
        const double distance = plane.d - (plane.nx * o[0] + plane.ny * o[1] + plane.nz * o[2]);
        if (denom == 0.0) {
          inside = distance >= 0.0;
          continue;
        }
        const double t = distance / denom;
        if (denom < 0.0) {
          if (t > t_in) {
            t_in = t;
            entering = &plane;
          }
        } else {
          t_out = std::min(t_out, t);
        }
        inside = t_in <= t_out;
      }
      if (!inside || entering == nullptr) continue;  // missed, or the sensor is inside
      normal[0] = entering->nx;
      normal[1] = entering->ny;
      normal[2] = entering->nz;
      material = entering->material;
    } else {
      double oc[3], dc[3];
      for (int a = 0; a < 3; ++a) {
        oc[a] = (o[a] - primitive.centre[a]) / primitive.radii[a];
        dc[a] = d[a] / primitive.radii[a];
      }
      const double qa = dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2];
      const double qb = oc[0] * dc[0] + oc[1] * dc[1] + oc[2] * dc[2];
      const double qc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - 1.0;
      const double disc = qb * qb - qa * qc;
      if (disc < 0.0) continue;
      const double root = std::sqrt(disc);
      t_in = (-qb - root) / qa;
      t_out = (-qb + root) / qa;
      if (t_in <= 0.0) continue;
      double norm = 0.0;
      for (int a = 0; a < 3; ++a) {
        normal[a] = (oc[a] + t_in * dc[a]) / primitive.radii[a];
        norm += normal[a] * normal[a];
      }
      norm = std::sqrt(norm);
      for (double& n : normal) n /= norm;
    }
    double cosine = std::abs(normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]);
    const Material& look = world.materials[material];
    if (look.kind == MaterialKind::kFoliage) {
      // Leaves: the ray stops a uniform 0..2 mean free paths in, or passes if that is beyond.
      const double depth = 2.0 * look.p[0] * rng.unit();
      if (t_in + depth >= t_out) continue;
      t_in += depth;
      cosine = 0.3 + 0.7 * rng.unit();  // leaves face every way
    } else if (look.kind == MaterialKind::kMesh) {
      if (rng.unit() < look.p[0]) continue;
    }
    if (t_in >= best.t) continue;
    best.t = t_in;
    best.t_exit = t_out;
    best.cosine = cosine;
    best.material = material;
    for (int a = 0; a < 3; ++a) {
      best.local[a] = o[a] + t_in * d[a];
      best.normal[a] = normal[a];
    }
    best.found = true;
  }
  return best;
}

}  // namespace cn3d::synth
