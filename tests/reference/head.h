// Plain reference of one CenterNet3D head module (spec §4) on PLANAR maps: Conv2d 3x3 pad 1 +
// bias, LeakyReLU, Conv2d 1x1 + bias, per-channel activation.
#pragma once

#include <vector>

#include "host/ops/head.h"

namespace cn3d::reference {

// input [in][H][W]; returns [out][H][W].
std::vector<float> head_module(const std::vector<float>& input, int height, int width,
                               const HeadModuleParams& module);

}  // namespace cn3d::reference
