#include "tests/reference/conv2d.h"

#include <cmath>
#include <stdexcept>

namespace cn3d::reference {

float leaky_relu(float x) { return x > 0.0f ? x : 0.01f * x; }
float sigmoid(float x) {
  return static_cast<float>(1.0 / (1.0 + std::exp(-static_cast<double>(x))));
}

float epilogue(double sum, const std::optional<BatchNorm>& batch_norm, size_t c, bool leaky) {
  if (batch_norm) {
    const BatchNorm& bn = *batch_norm;
    sum = (sum - bn.running_mean[c]) / std::sqrt(static_cast<double>(bn.running_var[c]) + bn.eps) *
              bn.weight[c] +
          bn.bias[c];
  }
  const auto v = static_cast<float>(sum);
  return leaky ? leaky_relu(v) : v;
}

std::vector<float> conv2d(const std::vector<float>& input, int height, int width,
                          const Conv2dParams& p) {
  const int k = p.kernel_size, pad = k / 2;
  if (input.size() != static_cast<size_t>(p.in_channels) * height * width)
    throw std::invalid_argument("reference::conv2d: input size");
  std::vector<float> out(static_cast<size_t>(p.out_channels) * height * width);
  for (int co = 0; co < p.out_channels; ++co)
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x) {
        double sum = p.bias.empty() ? 0.0 : p.bias[static_cast<size_t>(co)];
        for (int ci = 0; ci < p.in_channels; ++ci)
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const int iy = y + ky - pad, ix = x + kx - pad;
              if (iy < 0 || iy >= height || ix < 0 || ix >= width) continue;
              sum += static_cast<double>(
                         p.weight[((static_cast<size_t>(co) * p.in_channels + ci) * k + ky) * k +
                                  kx]) *
                     input[(static_cast<size_t>(ci) * height + iy) * width + ix];
            }
        out[(static_cast<size_t>(co) * height + y) * width + x] =
            epilogue(sum, p.batch_norm, static_cast<size_t>(co), p.leaky_relu);
      }
  return out;
}

}  // namespace cn3d::reference
