#include "tests/reference/deform_conv2d.h"

#include <cmath>
#include <cstddef>
#include <stdexcept>

namespace cn3d::ref {
namespace {

size_t plane_index(int c, int y, int x, int height, int width) {
  return (static_cast<size_t>(c) * static_cast<size_t>(height) + static_cast<size_t>(y)) *
             static_cast<size_t>(width) +
         static_cast<size_t>(x);
}

void check_sizes(const std::vector<float>& input, PlanarShape in, const std::vector<float>& weight,
                 int out_channels, const std::vector<float>& bias) {
  const size_t plane = static_cast<size_t>(in.height) * static_cast<size_t>(in.width);
  if (input.size() != static_cast<size_t>(in.channels) * plane)
    throw std::invalid_argument("reference conv: input size does not match the shape");
  if (weight.size() != static_cast<size_t>(out_channels) * static_cast<size_t>(in.channels) * 9)
    throw std::invalid_argument("reference conv: weight is not [Cout][Cin][3][3]");
  if (!bias.empty() && bias.size() != static_cast<size_t>(out_channels))
    throw std::invalid_argument("reference conv: bias is not [Cout]");
}

}  // namespace

double bilinear_sample(const float* plane, int height, int width, double h, double w) {
  if (!(h > -1.0 && h < height && w > -1.0 && w < width)) return 0.0;
  const int h_low = static_cast<int>(std::floor(h));
  const int w_low = static_cast<int>(std::floor(w));
  const int h_high = h_low + 1;
  const int w_high = w_low + 1;
  const double lh = h - h_low;
  const double lw = w - w_low;
  const double hh = 1.0 - lh;
  const double hw = 1.0 - lw;
  auto at = [&](int y, int x) -> double {
    if (y < 0 || y >= height || x < 0 || x >= width) return 0.0;  // neighbour outside: 0
    return plane[static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)];
  };
  return hh * hw * at(h_low, w_low) + hh * lw * at(h_low, w_high) + lh * hw * at(h_high, w_low) +
         lh * lw * at(h_high, w_high);
}

std::vector<float> deform_conv2d_3x3(const std::vector<float>& input, PlanarShape in,
                                     const std::vector<float>& offset_mask,
                                     const std::vector<float>& weight, int out_channels,
                                     const std::vector<float>& bias) {
  check_sizes(input, in, weight, out_channels, bias);
  const int H = in.height, W = in.width;
  const size_t plane = static_cast<size_t>(H) * static_cast<size_t>(W);
  if (offset_mask.size() != 27 * plane)
    throw std::invalid_argument("reference DCNv2: offset_mask is not [27][H][W]");
  std::vector<float> out(static_cast<size_t>(out_channels) * plane);
  for (int co = 0; co < out_channels; ++co)
    for (int ho = 0; ho < H; ++ho)
      for (int wo = 0; wo < W; ++wo) {
        double sum = bias.empty() ? 0.0 : bias[static_cast<size_t>(co)];
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) {
            const int t = i * 3 + j;
            const double dy = offset_mask[plane_index(2 * t, ho, wo, H, W)];
            const double dx = offset_mask[plane_index(2 * t + 1, ho, wo, H, W)];
            const double logit = offset_mask[plane_index(18 + t, ho, wo, H, W)];
            const double mask = 1.0 / (1.0 + std::exp(-logit));
            const double h = ho - 1 + i + dy;
            const double w = wo - 1 + j + dx;
            for (int ci = 0; ci < in.channels; ++ci) {
              const double sample =
                  bilinear_sample(&input[plane_index(ci, 0, 0, H, W)], H, W, h, w);
              const double wt =
                  weight[((static_cast<size_t>(co) * in.channels + ci) * 3 + i) * 3 + j];
              sum += wt * mask * sample;
            }
          }
        out[plane_index(co, ho, wo, H, W)] = static_cast<float>(sum);
      }
  return out;
}

std::vector<float> plain_conv2d_3x3_pad1(const std::vector<float>& input, PlanarShape in,
                                         const std::vector<float>& weight, int out_channels,
                                         const std::vector<float>& bias) {
  check_sizes(input, in, weight, out_channels, bias);
  const int H = in.height, W = in.width;
  std::vector<float> out(static_cast<size_t>(out_channels) * H * W);
  for (int co = 0; co < out_channels; ++co)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        double sum = bias.empty() ? 0.0 : bias[static_cast<size_t>(co)];
        for (int ci = 0; ci < in.channels; ++ci)
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
              const int yy = y - 1 + i, xx = x - 1 + j;
              if (yy < 0 || yy >= H || xx < 0 || xx >= W) continue;  // zero padding
              sum += static_cast<double>(
                         weight[((static_cast<size_t>(co) * in.channels + ci) * 3 + i) * 3 + j]) *
                     input[plane_index(ci, yy, xx, H, W)];
            }
        out[plane_index(co, y, x, H, W)] = static_cast<float>(sum);
      }
  return out;
}

void affine_leaky_relu(std::vector<float>& planar, PlanarShape shape,
                       const std::vector<float>& scale, const std::vector<float>& shift, bool leaky,
                       float slope) {
  const size_t plane = static_cast<size_t>(shape.height) * static_cast<size_t>(shape.width);
  for (int c = 0; c < shape.channels; ++c)
    for (size_t k = 0; k < plane; ++k) {
      float& v = planar[static_cast<size_t>(c) * plane + k];
      if (!scale.empty()) v = v * scale[static_cast<size_t>(c)] + shift[static_cast<size_t>(c)];
      if (leaky && !(v > 0.0f)) v *= slope;
    }
}

}  // namespace cn3d::ref
