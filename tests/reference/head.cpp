#include "tests/reference/head.h"

#include <cmath>

#include "tests/reference/conv2d.h"

namespace cn3d::reference {

std::vector<float> head_module(const std::vector<float>& input, int height, int width,
                               const HeadModuleParams& m) {
  Conv2dParams hidden;
  hidden.in_channels = m.in_channels;
  hidden.out_channels = m.hidden_channels;
  hidden.kernel_size = 3;
  hidden.weight = m.hidden_weight;
  hidden.bias = m.hidden_bias;
  hidden.leaky_relu = true;
  Conv2dParams out;
  out.in_channels = m.hidden_channels;
  out.out_channels = m.out_channels;
  out.kernel_size = 1;
  out.weight = m.out_weight;
  out.bias = m.out_bias;
  auto result = conv2d(conv2d(input, height, width, hidden), height, width, out);
  const size_t plane = static_cast<size_t>(height) * static_cast<size_t>(width);
  for (int co = 0; co < m.out_channels; ++co)
    for (size_t i = 0; i < plane; ++i) {
      float& v = result[static_cast<size_t>(co) * plane + i];
      switch (m.activations[static_cast<size_t>(co)]) {
        case HeadActivation::kSigmoid:
          v = sigmoid(v);
          break;
        case HeadActivation::kCentredSigmoid:
          v = sigmoid(v) - 0.5f;
          break;
        case HeadActivation::kTanh:
          v = static_cast<float>(std::tanh(static_cast<double>(v)));
          break;
        case HeadActivation::kNone:
          break;
      }
    }
  return result;
}

}  // namespace cn3d::reference
