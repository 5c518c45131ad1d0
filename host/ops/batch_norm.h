// BatchNorm at inference is a per-channel affine map, y = scale * x + shift; every op folds it
// into its weights and bias once, at model load (spec §2, §3: eps 1e-3 in CenterNet3D).
#pragma once

#include <cmath>
#include <stdexcept>
#include <vector>

namespace cn3d {

struct BatchNorm {
  std::vector<float> weight;  // gamma
  std::vector<float> bias;    // beta
  std::vector<float> running_mean;
  std::vector<float> running_var;
  float eps = 1e-3f;
};

struct ChannelAffine {
  std::vector<float> scale;
  std::vector<float> shift;
};

// scale = gamma / sqrt(var + eps), shift = beta - mean * scale, computed in double and rounded
// once. Mismatched sizes or a negative variance: std::invalid_argument.
inline ChannelAffine fold_batch_norm(const BatchNorm& bn) {
  const size_t n = bn.weight.size();
  if (bn.bias.size() != n || bn.running_mean.size() != n || bn.running_var.size() != n)
    throw std::invalid_argument("BatchNorm: weight, bias, mean and var sizes differ");
  ChannelAffine affine{std::vector<float>(n), std::vector<float>(n)};
  for (size_t c = 0; c < n; ++c) {
    if (!(bn.running_var[c] >= 0.0f))
      throw std::invalid_argument("BatchNorm: running_var must be >= 0");
    const double scale = bn.weight[c] / std::sqrt(static_cast<double>(bn.running_var[c]) + bn.eps);
    affine.scale[c] = static_cast<float>(scale);
    affine.shift[c] = static_cast<float>(bn.bias[c] - bn.running_mean[c] * scale);
  }
  return affine;
}

}  // namespace cn3d
