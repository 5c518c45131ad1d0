#include "host/ops/feature_map.h"

#include <stdexcept>

namespace cn3d {

std::vector<float> planar_to_blocked(std::span<const float> planar, const FeatureMapShape& shape) {
  const size_t plane = static_cast<size_t>(shape.height) * static_cast<size_t>(shape.width);
  if (planar.size() != static_cast<size_t>(shape.channels) * plane)
    throw std::invalid_argument("planar_to_blocked: size does not match the shape");
  std::vector<float> blocked(shape.padded_size(), 0.0f);
  for (int c = 0; c < shape.channels; ++c)
    for (int y = 0; y < shape.height; ++y)
      for (int x = 0; x < shape.width; ++x)
        blocked[shape.index(c, y, x)] =
            planar[static_cast<size_t>(c) * plane + static_cast<size_t>(y) * shape.width + x];
  return blocked;
}

std::vector<float> blocked_to_planar(std::span<const float> blocked, const FeatureMapShape& shape) {
  if (blocked.size() != shape.padded_size())
    throw std::invalid_argument("blocked_to_planar: size does not match the shape");
  const size_t plane = static_cast<size_t>(shape.height) * static_cast<size_t>(shape.width);
  std::vector<float> planar(static_cast<size_t>(shape.channels) * plane);
  for (int c = 0; c < shape.channels; ++c)
    for (int y = 0; y < shape.height; ++y)
      for (int x = 0; x < shape.width; ++x)
        planar[static_cast<size_t>(c) * plane + static_cast<size_t>(y) * shape.width + x] =
            blocked[shape.index(c, y, x)];
  return planar;
}

}  // namespace cn3d
