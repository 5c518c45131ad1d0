#include "tests/reference/conv_transpose2d.h"

#include <cmath>
#include <stdexcept>

#include "tests/reference/conv2d.h"

namespace cn3d::reference {

std::vector<float> conv_transpose2d(const std::vector<float>& input, int height, int width,
                                    const ConvTranspose2dParams& p) {
  if (input.size() != static_cast<size_t>(p.in_channels) * height * width)
    throw std::invalid_argument("reference::conv_transpose2d: input size");
  const int ho = 2 * height, wo = 2 * width;
  std::vector<float> out(static_cast<size_t>(p.out_channels) * ho * wo);
  for (int co = 0; co < p.out_channels; ++co)
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox) {
        const int y = oy / 2, dy = oy % 2, x = ox / 2, dx = ox % 2;
        double sum = p.bias.empty() ? 0.0 : p.bias[static_cast<size_t>(co)];
        for (int ci = 0; ci < p.in_channels; ++ci)
          sum +=
              static_cast<double>(
                  p.weight[((static_cast<size_t>(ci) * p.out_channels + co) * 2 + dy) * 2 + dx]) *
              input[(static_cast<size_t>(ci) * height + y) * width + x];
        out[(static_cast<size_t>(co) * ho + oy) * wo + ox] =
            epilogue(sum, p.batch_norm, static_cast<size_t>(co), p.leaky_relu);
      }
  return out;
}

}  // namespace cn3d::reference
