#include "host/ops/conv2d.h"

#include <span>
#include <stdexcept>
#include <string>

#include "host/ops/conv_common.h"
#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

Conv2dTunables default_conv2d_tunables(const rt::DeviceInfo& device) {
  // CPU (PoCL, AVX2): 4 pixels x 16 channels = 8 float8 accumulators, measured best at 128
  // channels (docs/conv2d.md). GPU: fewer registers per work-item, more work-items.
  if (device.is_gpu()) return {.tile_w = 2, .oc_blocks = 1, .local_x = 32};
  return {.tile_w = 4, .oc_blocks = 2, .local_x = 8};
}

namespace {

void validate(const Conv2dParams& p) {
  if (p.in_channels <= 0 || p.out_channels <= 0)
    throw std::invalid_argument("Conv2d: channel counts must be positive");
  if (p.kernel_size != 1 && p.kernel_size != 3)
    throw std::invalid_argument("Conv2d: kernel_size must be 1 or 3");
  const size_t k2 = static_cast<size_t>(p.kernel_size) * static_cast<size_t>(p.kernel_size);
  if (p.weight.size() != static_cast<size_t>(p.out_channels) * p.in_channels * k2)
    throw std::invalid_argument("Conv2d: weight size is not out * in * k * k");
  if (!p.bias.empty() && p.bias.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("Conv2d: bias size is not out_channels");
  if (p.batch_norm && p.batch_norm->weight.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("Conv2d: BatchNorm size is not out_channels");
}

}  // namespace

PackedConv2d pack_conv2d(const Conv2dParams& p, int oc_blocks) {
  validate(p);
  if (oc_blocks <= 0) throw std::invalid_argument("pack_conv2d: oc_blocks must be positive");
  const int k = p.kernel_size;
  const int cin_blocks = (p.in_channels + kChannelBlock - 1) / kChannelBlock;
  const int cout_blocks = (p.out_channels + kChannelBlock - 1) / kChannelBlock;
  PackedConv2d packed;
  packed.groups = (cout_blocks + oc_blocks - 1) / oc_blocks;
  const size_t padded_out = static_cast<size_t>(packed.groups) * oc_blocks * kChannelBlock;
  const FoldedEpilogue epilogue = fold_epilogue(p.out_channels, padded_out, p.bias, p.batch_norm);
  const std::vector<float>& scale = epilogue.scale;
  packed.shift = epilogue.shift;
  packed.weight.assign(
      padded_out * static_cast<size_t>(cin_blocks) * kChannelBlock * static_cast<size_t>(k * k),
      0.0f);
  for (int co = 0; co < p.out_channels; ++co) {
    const int block = co / kChannelBlock, lane = co % kChannelBlock;
    const int g = block / oc_blocks, ob = block % oc_blocks;
    for (int ci = 0; ci < p.in_channels; ++ci) {
      const int cib = ci / kChannelBlock, cl = ci % kChannelBlock;
      for (int ky = 0; ky < k; ++ky)
        for (int kx = 0; kx < k; ++kx) {
          const size_t src = ((static_cast<size_t>(co) * p.in_channels + ci) * k + ky) * k + kx;
          const size_t dst =
              (((((static_cast<size_t>(g) * cin_blocks + cib) * k + ky) * k + kx) * kChannelBlock +
                cl) *
                   oc_blocks +
               ob) *
                  kChannelBlock +
              lane;
          packed.weight[dst] = p.weight[src] * scale[static_cast<size_t>(co)];
        }
    }
  }
  return packed;
}

Conv2d::Conv2d(rt::Context& context, const Conv2dParams& params,
               std::optional<Conv2dTunables> tunables)
    : context_(context),
      in_channels_(params.in_channels),
      out_channels_(params.out_channels),
      kernel_size_(params.kernel_size),
      tunables_(tunables.value_or(default_conv2d_tunables(context.device()))) {
  if (tunables_.tile_w <= 0 || tunables_.oc_blocks <= 0 || tunables_.local_x <= 0)
    throw std::invalid_argument("Conv2d: tunables must be positive");
  const PackedConv2d packed = pack_conv2d(params, tunables_.oc_blocks);
  groups_ = packed.groups;
  auto& queue = context.queue();
  weight_ = rt::Buffer<float>(context, packed.weight.size(), CL_MEM_READ_ONLY);
  weight_.write(queue, std::span<const float>(packed.weight));
  shift_ = rt::Buffer<float>(context, packed.shift.size(), CL_MEM_READ_ONLY);
  shift_.write(queue, std::span<const float>(packed.shift));
  kernel_ = context.kernel("conv2d.cl", "conv2d",
                           rt::BuildOptions()
                               .define("KSIZE", kernel_size_)
                               .define("TILE_W", tunables_.tile_w)
                               .define("OC_BLOCKS", tunables_.oc_blocks)
                               .define("ACTIVATION", params.leaky_relu ? 1 : 0));
}

double Conv2d::flops(int height, int width) const {
  return 2.0 * in_channels_ * out_channels_ * kernel_size_ * kernel_size_ *
         static_cast<double>(height) * width;
}

void Conv2d::run(const rt::Buffer<float>& input, int height, int width, rt::Buffer<float>& output) {
  if (height <= 0 || width <= 0) throw std::invalid_argument("Conv2d::run: empty map");
  const FeatureMapShape in_shape{in_channels_, height, width};
  const FeatureMapShape out_shape = output_shape(height, width);
  if (input.size() < in_shape.padded_size() || output.size() < out_shape.padded_size())
    throw std::invalid_argument("Conv2d::run: buffer smaller than the CHW8 map (" +
                                std::to_string(input.size()) + " / " +
                                std::to_string(output.size()) + " floats)");
  set_conv_args(kernel_, input, weight_, shift_, output, height, width, in_shape.channel_blocks(),
                out_shape.channel_blocks());
  const size_t tiles = (static_cast<size_t>(width) + static_cast<size_t>(tunables_.tile_w) - 1) /
                       static_cast<size_t>(tunables_.tile_w);
  const size_t local = static_cast<size_t>(tunables_.local_x);
  context_.enqueue(kernel_, kernel_size_ == 3 ? "conv2d_3x3" : "conv2d_1x1",
                   cl::NDRange(round_up(tiles, local), static_cast<size_t>(height),
                               static_cast<size_t>(groups_)),
                   cl::NDRange(local, 1, 1));
}

}  // namespace cn3d
