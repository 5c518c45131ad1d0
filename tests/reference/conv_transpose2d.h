// Plain reference of ConvTranspose2d kernel 2, stride 2, pad 0, on PLANAR maps, in double.
#pragma once

#include <vector>

#include "host/ops/conv_transpose2d.h"

namespace cn3d::reference {

// input [in][H][W]; returns [out][2H][2W]: out[co][2y+dy][2x+dx] = sum_ci in[ci][y][x] *
// W[ci][co][dy][dx], then bias, BatchNorm (unfolded) and LeakyReLU as params say.
std::vector<float> conv_transpose2d(const std::vector<float>& input, int height, int width,
                                    const ConvTranspose2dParams& params);

}  // namespace cn3d::reference
