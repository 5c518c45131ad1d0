// Plain references for the dense conv ops, on PLANAR [C][H][W] maps, accumulating in double.
#pragma once

#include <optional>
#include <vector>

#include "host/ops/conv2d.h"

namespace cn3d::reference {

// Conv2d stride 1, zero padding kernel_size / 2, then bias, BatchNorm (unfolded: (x - mean) /
// sqrt(var + eps) * gamma + beta) and LeakyReLU(0.01), as params say. Returns [out][H][W].
std::vector<float> conv2d(const std::vector<float>& input, int height, int width,
                          const Conv2dParams& params);

// The conv epilogue of the references: BatchNorm (unfolded, if any) of channel c, then
// LeakyReLU if asked, rounded to float once.
float epilogue(double sum, const std::optional<BatchNorm>& batch_norm, size_t channel, bool leaky);

// Elementwise LeakyReLU(0.01), sigmoid, tanh.
float leaky_relu(float x);
float sigmoid(float x);

}  // namespace cn3d::reference
