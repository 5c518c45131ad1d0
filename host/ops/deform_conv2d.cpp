#include "host/ops/deform_conv2d.h"

#include <span>
#include <stdexcept>
#include <string>

#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {
namespace {

void validate(const DeformConv2dParams& p, int height, int width, const DeformConv2dTunables& t) {
  if (p.in_channels <= 0 || p.out_channels <= 0)
    throw std::invalid_argument("DeformConv2d: channel counts must be positive");
  if (height <= 0 || width <= 0)
    throw std::invalid_argument("DeformConv2d: height and width must be positive");
  if (p.weight.size() != static_cast<size_t>(p.out_channels) * p.in_channels * 9)
    throw std::invalid_argument("DeformConv2d: weight is not [Cout][Cin][3][3]");
  if (!p.bias.empty() && p.bias.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("DeformConv2d: bias is not [Cout]");
  if (p.batch_norm && p.batch_norm->weight.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("DeformConv2d: BatchNorm is not [Cout]");
  if (t.co_tile <= 0 || t.co_tile % kChannelBlock != 0 || t.pix_sub <= 0 || t.pix_tile <= 0 ||
      (t.stage_columns && t.pix_tile % t.pix_sub != 0) || t.local_x <= 0 || t.local_y <= 0 ||
      t.local_z <= 0 || t.taps_per_block <= 0 || 9 % t.taps_per_block != 0 ||
      !is_accumulator_width(t.vector) || t.co_tile % t.vector != 0)
    throw std::invalid_argument("DeformConv2d: invalid tunables");
}

}  // namespace

DeformConv2dTunables default_deform_conv2d_tunables(const rt::DeviceInfo& device) {
  DeformConv2dTunables t;
  if (device.gpu_tunables) {
    t.stage_columns = false;
    t.co_tile = 8;
    t.pix_sub = 2;
    t.local_x = 16;
    t.local_y = 4;
    t.local_z = 1;
    return t;
  }
  // Where the native float vector is 16 wide (PoCL on AVX-512), 4 pixels x 32 channels in
  // float16 accumulators: 1.3-1.5x the float8 4 x 16 tile there (docs/deform_conv2d.md).
  if (device.cpu_vector_width() == 16) {
    t.co_tile = 32;
    t.vector = 16;
  }
  return t;
}

DeformConv2d::DeformConv2d(rt::Context& context, const DeformConv2dParams& params, int height,
                           int width)
    : DeformConv2d(context, params, height, width,
                   default_deform_conv2d_tunables(context.device())) {}

DeformConv2d::DeformConv2d(rt::Context& context, const DeformConv2dParams& params, int height,
                           int width, const DeformConv2dTunables& tunables)
    : context_(context),
      in_channels_(params.in_channels),
      out_channels_(params.out_channels),
      height_(height),
      width_(width),
      tunables_(tunables) {
  validate(params, height, width, tunables);
  const int cin_blocks = input_shape().channel_blocks();
  const int cout_blocks = output_shape().channel_blocks();
  const int co_tile = tunables_.co_tile;
  const int cout_tiles = (cout_blocks * kChannelBlock + co_tile - 1) / co_tile;
  const size_t cin_pad = static_cast<size_t>(cin_blocks) * kChannelBlock;
  const size_t cout_pad = static_cast<size_t>(cout_tiles) * co_tile;

  // [cout tile][tap][input channel][co within tile]; padding channels stay zero.
  std::vector<float> packed(cout_pad * 9 * cin_pad, 0.0f);
  for (int co = 0; co < out_channels_; ++co)
    for (int ci = 0; ci < in_channels_; ++ci)
      for (int t = 0; t < 9; ++t) {
        const size_t tile = static_cast<size_t>(co / co_tile);
        const size_t dst = ((tile * 9 + static_cast<size_t>(t)) * cin_pad + ci) * co_tile +
                           static_cast<size_t>(co % co_tile);
        packed[dst] = params.weight[(static_cast<size_t>(co) * in_channels_ + ci) * 9 + t];
      }

  // out = (acc + bias) * bn_scale + bn_shift = acc * scale + shift; zero for padding channels.
  std::vector<float> scale(cout_pad, 0.0f), shift(cout_pad, 0.0f);
  std::optional<ChannelAffine> bn;
  if (params.batch_norm) bn = fold_batch_norm(*params.batch_norm);
  for (int co = 0; co < out_channels_; ++co) {
    const size_t c = static_cast<size_t>(co);
    const float b = params.bias.empty() ? 0.0f : params.bias[c];
    scale[c] = bn ? bn->scale[c] : 1.0f;
    shift[c] = bn ? b * bn->scale[c] + bn->shift[c] : b;
  }

  auto& queue = context.queue();
  weights_ = rt::Buffer<float>(context, packed.size(), CL_MEM_READ_ONLY);
  weights_.write(queue, std::span<const float>(packed));
  scale_ = rt::Buffer<float>(context, scale.size(), CL_MEM_READ_ONLY);
  scale_.write(queue, std::span<const float>(scale));
  shift_ = rt::Buffer<float>(context, shift.size(), CL_MEM_READ_ONLY);
  shift_.write(queue, std::span<const float>(shift));

  kernel_ = context.kernel("deform_conv2d.cl", "deform_conv2d_3x3",
                           rt::BuildOptions()
                               .define("CIN_BLOCKS", cin_blocks)
                               .define("COUT_BLOCKS", cout_blocks)
                               .define("CO_TILE", co_tile)
                               .define("PIX_TILE", tunables_.pix_tile)
                               .define("PIX_SUB", tunables_.pix_sub)
                               .define("STAGE_COLUMNS", tunables_.stage_columns ? 1 : 0)
                               .define("TAPS_PER_BLOCK", tunables_.taps_per_block)
                               .define("APPLY_LEAKY", params.leaky_relu ? 1 : 0)
                               .define("ACC_VEC", tunables_.vector));
}

double DeformConv2d::flops() const {
  return 2.0 * out_channels_ * in_channels_ * 9.0 * height_ * static_cast<double>(width_);
}

void DeformConv2d::run(const rt::Buffer<float>& input, const rt::Buffer<float>& offset_mask,
                       rt::Buffer<float>& output) {
  if (input.size() != input_shape().padded_size())
    throw std::invalid_argument("DeformConv2d::run: input size does not match " +
                                std::to_string(in_channels_) + " channels CHW8");
  if (offset_mask.size() != offset_mask_shape().padded_size())
    throw std::invalid_argument("DeformConv2d::run: offset_mask is not 27 (32) channels CHW8");
  if (output.size() != output_shape().padded_size())
    throw std::invalid_argument("DeformConv2d::run: output size does not match " +
                                std::to_string(out_channels_) + " channels CHW8");
  rt::check(kernel_.setArg(0, input.cl()), "clSetKernelArg(input)");
  rt::check(kernel_.setArg(1, offset_mask.cl()), "clSetKernelArg(offset_mask)");
  rt::check(kernel_.setArg(2, weights_.cl()), "clSetKernelArg(weights)");
  rt::check(kernel_.setArg(3, scale_.cl()), "clSetKernelArg(scale)");
  rt::check(kernel_.setArg(4, shift_.cl()), "clSetKernelArg(shift)");
  rt::check(kernel_.setArg(5, output.cl()), "clSetKernelArg(output)");
  rt::check(kernel_.setArg(6, static_cast<cl_int>(height_)), "clSetKernelArg(H)");
  rt::check(kernel_.setArg(7, static_cast<cl_int>(width_)), "clSetKernelArg(W)");
  const auto& t = tunables_;
  const size_t lx = static_cast<size_t>(t.local_x), ly = static_cast<size_t>(t.local_y);
  const size_t w = static_cast<size_t>(width_), h = static_cast<size_t>(height_);
  if (t.stage_columns) {
    const size_t tiles =
        (w + static_cast<size_t>(t.pix_tile) - 1) / static_cast<size_t>(t.pix_tile);
    context_.enqueue(kernel_, "deform_conv2d_3x3",
                     cl::NDRange(round_up(tiles, lx), round_up(h, ly)), cl::NDRange(lx, ly));
  } else {
    const size_t tiles = (w + static_cast<size_t>(t.pix_sub) - 1) / static_cast<size_t>(t.pix_sub);
    const size_t cout_tiles = (static_cast<size_t>(output_shape().padded_channels()) +
                               static_cast<size_t>(t.co_tile) - 1) /
                              static_cast<size_t>(t.co_tile);
    const size_t lz = static_cast<size_t>(t.local_z);
    context_.enqueue(kernel_, "deform_conv2d_3x3",
                     cl::NDRange(round_up(tiles, lx), round_up(h, ly), round_up(cout_tiles, lz)),
                     cl::NDRange(lx, ly, lz));
  }
}

}  // namespace cn3d
