// Plain references of the modulated deformable convolution (DCNv2, spec §3, mmcv
// ModulatedDeformConv2d) and of the plain 3x3 convolution it reduces to with zero offsets and
// mask 1. Planar [C][H][W] layout, double accumulation, loops written to follow the spec text,
// not for speed.
#pragma once

#include <vector>

namespace cn3d::ref {

struct PlanarShape {
  int channels = 0;
  int height = 0;
  int width = 0;
};

// DCNv2, 3x3 kernel, pad 1, stride 1, dilation 1, one deform group.
// input [Cin][H][W]; offset_mask [27][H][W] raw offset-conv output (channels 0..17 offsets,
// dy = ch[2t], dx = ch[2t+1] for tap t = i*3 + j; channels 18..26 mask logits, mask = sigmoid);
// weight [Cout][Cin][3][3]; bias [Cout] or empty. Returns [Cout][H][W] before BN/activation.
std::vector<float> deform_conv2d_3x3(const std::vector<float>& input, PlanarShape in,
                                     const std::vector<float>& offset_mask,
                                     const std::vector<float>& weight, int out_channels,
                                     const std::vector<float>& bias);

// The bilinear sample of one input plane at (h, w) with the spec's out-of-range rules: 0 unless
// -1 < h < H and -1 < w < W; inside, the blend of the 4 integer neighbours, a neighbour outside
// the map counting 0.
double bilinear_sample(const float* plane, int height, int width, double h, double w);

// Plain Conv2d 3x3, pad 1, stride 1 (the zero-offset check of DCNv2; not the conv2d op's
// reference): weight [Cout][Cin][3][3], bias [Cout] or empty.
std::vector<float> plain_conv2d_3x3_pad1(const std::vector<float>& input, PlanarShape in,
                                         const std::vector<float>& weight, int out_channels,
                                         const std::vector<float>& bias);

// In place, per channel: y = x * scale[c] + shift[c] (folded BatchNorm; empty = identity), then
// LeakyReLU(slope) if leaky.
void affine_leaky_relu(std::vector<float>& planar, PlanarShape shape,
                       const std::vector<float>& scale, const std::vector<float>& shift, bool leaky,
                       float slope = 0.01f);

}  // namespace cn3d::ref
