// Modulated deformable convolution (DCNv2, spec §3: backbone.deblocks.0.0.conv.dcnv2), with its
// bias, folded BatchNorm and LeakyReLU fused. Kernel 3x3, pad 1, stride 1, one deform group.
// The 27-channel offset/mask map comes from the offset conv (a plain Conv2d op) as raw values:
// this op applies the sigmoid to the mask channels itself. Design: docs/deform_conv2d.md.
#pragma once

#include <optional>
#include <vector>

#include "host/ops/batch_norm.h"
#include "host/ops/feature_map.h"
#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d {

// Channels of the offset/mask input: 18 offsets (dy, dx per tap) + 9 mask logits.
inline constexpr int kDeformOffsetMaskChannels = 27;

struct DeformConv2dParams {
  int in_channels = 0;
  int out_channels = 0;
  std::vector<float> weight;            // [Cout][Cin][3][3], PyTorch layout
  std::vector<float> bias;              // [Cout], or empty for none
  std::optional<BatchNorm> batch_norm;  // applied after the bias, folded at construction
  bool leaky_relu = true;               // LeakyReLU(0.01) last
};

// Compile-time tunables of kernels/deform_conv2d.cl (see the file for their meaning).
struct DeformConv2dTunables {
  bool stage_columns = true;  // CPU schedule (sampled column in private memory) or GPU one
  int co_tile = 16;           // output channels per work-item register tile (multiple of 8)
  int pix_tile = 8;           // pixels per work-item (stage_columns only)
  int pix_sub = 4;            // pixels per register tile
  int taps_per_block = 9;     // K blocking of the staged GEMM, in taps (1, 3 or 9)
  int local_x = 1;            // fixed work-group size (x: pixel tiles, y: rows)
  int local_y = 1;
  int local_z = 1;  // (stage_columns == false: output-channel tiles)
  // Accumulator width: 8 floats (one channel block), or 16 (two, for devices whose native float
  // vector is 16 wide); co_tile must be a multiple of it. Same results either way.
  int vector = 8;
};

// Defaults per device type: measured on PoCL CPU (docs/deform_conv2d.md); the GPU entry is a
// plausible starting point, not tuned.
DeformConv2dTunables default_deform_conv2d_tunables(const rt::DeviceInfo& device);

class DeformConv2d {
 public:
  // Validates the parameters, folds bias + BN into one per-channel affine, repacks the weights
  // and uploads them (once, here), and builds the kernel for this channel count.
  DeformConv2d(rt::Context& context, const DeformConv2dParams& params, int height, int width);
  DeformConv2d(rt::Context& context, const DeformConv2dParams& params, int height, int width,
               const DeformConv2dTunables& tunables);

  // input: CHW8 of input_shape(); offset_mask: CHW8 of offset_mask_shape() (27 raw channels,
  // padded to 32); output: CHW8 of output_shape(). Only sets arguments and enqueues; results
  // are ready once the queue has finished. Sizes are checked (std::invalid_argument). The
  // output must not alias either input. Allocates nothing (weights live on the device since
  // construction).
  void run(const rt::Buffer<float>& input, const rt::Buffer<float>& offset_mask,
           rt::Buffer<float>& output);

  FeatureMapShape input_shape() const { return {in_channels_, height_, width_}; }
  FeatureMapShape offset_mask_shape() const { return {kDeformOffsetMaskChannels, height_, width_}; }
  FeatureMapShape output_shape() const { return {out_channels_, height_, width_}; }
  const DeformConv2dTunables& tunables() const { return tunables_; }
  // 2 * Cout * Cin * 9 * H * W (the multiply-adds of the GEMM part, counted twice).
  double flops() const;

 private:
  rt::Context& context_;
  int in_channels_;
  int out_channels_;
  int height_;
  int width_;
  DeformConv2dTunables tunables_;
  cl::Kernel kernel_;
  rt::Buffer<float> weights_;
  rt::Buffer<float> scale_;
  rt::Buffer<float> shift_;
};

}  // namespace cn3d
