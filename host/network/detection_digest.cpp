#include "host/network/detection_digest.h"

#include <bit>
#include <cstdio>

namespace cn3d {
namespace {

// FNV-1a over 64-bit words: simple, and the same on every machine.
class Fnv1a {
 public:
  void add(uint64_t word) {
    for (int byte = 0; byte < 8; ++byte) {
      state_ ^= (word >> (8 * byte)) & 0xFFu;
      state_ *= 0x100000001B3ull;
    }
  }
  void add(float value) { add(static_cast<uint64_t>(std::bit_cast<uint32_t>(value))); }
  uint64_t value() const { return state_; }

 private:
  uint64_t state_ = 0xCBF29CE484222325ull;
};

}  // namespace

uint64_t detection_digest(const Detection& detection) {
  Fnv1a hash;
  hash.add(static_cast<uint64_t>(detection.num_voxels));
  hash.add(static_cast<uint64_t>(detection.candidates));
  const VoxelizationStats& v = detection.voxelization;
  for (size_t count :
       {v.points_in, v.points_kept, v.out_of_range, v.voxel_full, v.dropped_at_voxel_cap})
    hash.add(static_cast<uint64_t>(count));
  hash.add(static_cast<uint64_t>(detection.boxes.size()));
  for (const Box& box : detection.boxes) {
    hash.add(static_cast<uint64_t>(box.cls));
    for (float value : {box.score, box.x, box.y, box.z, box.l, box.w, box.h, box.yaw})
      hash.add(value);
    hash.add(static_cast<uint64_t>(box.has_velocity));
    if (box.has_velocity) {
      hash.add(box.velocity[0]);
      hash.add(box.velocity[1]);
    }
  }
  return hash.value();
}

std::string digest_hex(uint64_t digest) {
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(digest));
  return text;
}

}  // namespace cn3d
