// Pieces shared by the dense conv ops (conv2d, conv_transpose2d): the folded epilogue and the
// common kernel argument list.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "host/ops/batch_norm.h"
#include "runtime/buffer.h"
#include "runtime/error.h"

namespace cn3d {

// bias then BatchNorm as one per-channel affine map, y = scale * conv + shift, with scale 1
// and shift 0 on the padding channels up to `padded_channels`.
struct FoldedEpilogue {
  std::vector<float> scale;
  std::vector<float> shift;
};

inline FoldedEpilogue fold_epilogue(int out_channels, size_t padded_channels,
                                    const std::vector<float>& bias,
                                    const std::optional<BatchNorm>& batch_norm) {
  FoldedEpilogue e{std::vector<float>(padded_channels, 1.0f),
                   std::vector<float>(padded_channels, 0.0f)};
  const auto n = static_cast<size_t>(out_channels);
  for (size_t c = 0; c < n && !bias.empty(); ++c) e.shift[c] = bias[c];
  if (batch_norm) {
    const ChannelAffine affine = fold_batch_norm(*batch_norm);
    for (size_t c = 0; c < n; ++c) {
      e.scale[c] = affine.scale[c];
      e.shift[c] = affine.scale[c] * e.shift[c] + affine.shift[c];
    }
  }
  return e;
}

// Arguments 0..7 of conv2d and conv_transpose2d: (input, weights, shift, output, height, width,
// cin_blocks, cout_blocks).
inline void set_conv_args(cl::Kernel& kernel, const rt::Buffer<float>& input,
                          const rt::Buffer<float>& weight, const rt::Buffer<float>& shift,
                          const rt::Buffer<float>& output, int height, int width, int cin_blocks,
                          int cout_blocks) {
  rt::check(kernel.setArg(0, input.cl()), "clSetKernelArg(input)");
  rt::check(kernel.setArg(1, weight.cl()), "clSetKernelArg(weight)");
  rt::check(kernel.setArg(2, shift.cl()), "clSetKernelArg(shift)");
  rt::check(kernel.setArg(3, output.cl()), "clSetKernelArg(output)");
  rt::check(kernel.setArg(4, static_cast<cl_int>(height)), "clSetKernelArg(height)");
  rt::check(kernel.setArg(5, static_cast<cl_int>(width)), "clSetKernelArg(width)");
  rt::check(kernel.setArg(6, static_cast<cl_int>(cin_blocks)), "clSetKernelArg(cin_blocks)");
  rt::check(kernel.setArg(7, static_cast<cl_int>(cout_blocks)), "clSetKernelArg(cout_blocks)");
}

}  // namespace cn3d
