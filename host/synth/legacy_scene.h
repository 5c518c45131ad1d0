// The first synthetic scene generator, frozen: a 64-beam fan at 0.2 degree steps over a flat
// ground and five car-, three pedestrian- and two cyclist-sized boxes, 360 degrees, no labels'
// occlusion. Kept bit for bit because golden files (tests/data/reference) were made from its
// points; `make_synthetic_scene` with SceneStyle::kLegacy calls it.
#pragma once

#include <cstdint>

#include "host/synth/scene.h"

namespace cn3d {

SyntheticScene make_legacy_scene(uint64_t seed, int num_features);

}  // namespace cn3d
