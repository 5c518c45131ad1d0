// ConvTranspose2d kernel 2, stride 2, pad 0 on CHW8 maps, then optional bias, folded BatchNorm
// and LeakyReLU, fused (spec §3: backbone.deblocks.0.1 + BN deblocks.0.2). Kernel:
// kernels/conv_transpose2d.cl.
#pragma once

#include <optional>
#include <vector>

#include "host/ops/batch_norm.h"
#include "host/ops/feature_map.h"
#include "runtime/buffer.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace cn3d {

struct ConvTranspose2dTunables {
  int tile_w = 2;     // input pixels along W per work-item (2 * tile_w output pixels)
  int oc_blocks = 2;  // output channel blocks of 8 per work-item
  int local_x = 8;
  // Accumulator width: 8 floats (one block), or 16 (two adjacent blocks, for devices whose native
  // float vector is 16 wide; needs an even oc_blocks). Same results either way.
  int vector = 8;
};

ConvTranspose2dTunables default_conv_transpose2d_tunables(const rt::DeviceInfo& device);

struct ConvTranspose2dParams {
  int in_channels = 0;
  int out_channels = 0;
  std::vector<float> weight;            // PyTorch layout [in][out][2][2]
  std::vector<float> bias;              // [out], or empty (the checkpoint has none)
  std::optional<BatchNorm> batch_norm;  // after the bias when present
  bool leaky_relu = true;
};

class ConvTranspose2d {
 public:
  ConvTranspose2d(rt::Context& context, const ConvTranspose2dParams& params,
                  std::optional<ConvTranspose2dTunables> tunables = std::nullopt);

  // input: CHW8 {in_channels, height, width}; output: CHW8 {out_channels, 2 height, 2 width}.
  // Enqueues only.
  void run(const rt::Buffer<float>& input, int height, int width, rt::Buffer<float>& output);

  FeatureMapShape output_shape(int height, int width) const {
    return {out_channels_, 2 * height, 2 * width};
  }
  int in_channels() const { return in_channels_; }
  int out_channels() const { return out_channels_; }
  double flops(int height, int width) const {
    return 2.0 * in_channels_ * out_channels_ * 4.0 * height * static_cast<double>(width);
  }

 private:
  rt::Context& context_;
  int in_channels_;
  int out_channels_;
  ConvTranspose2dTunables tunables_;
  int groups_ = 0;
  rt::Buffer<float> weight_;
  rt::Buffer<float> shift_;
  cl::Kernel kernel_;
};

}  // namespace cn3d
