#include "host/ops/conv_transpose2d.h"

#include <span>
#include <stdexcept>

#include "host/ops/conv_common.h"
#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

ConvTranspose2dTunables default_conv_transpose2d_tunables(const rt::DeviceInfo& device) {
  // CPU: 2 input pixels x 2 taps x 16 channels = 8 float8 accumulators, measured ~1.8x the
  // 4 x 2 x 8 tile per CPU-second (docs/conv2d.md). GPU: a starting point, not measured here.
  // Where the native float vector is 16 wide (PoCL on AVX-512): 2 x 2 x 32 channels in 8 float16
  // accumulators, 1.3x the float8 tile there (docs/conv2d.md).
  if (device.gpu_tunables) return {.tile_w = 1, .oc_blocks = 1, .local_x = 32};
  if (device.cpu_vector_width() == 16)
    return {.tile_w = 2, .oc_blocks = 4, .local_x = 8, .vector = 16};
  return {.tile_w = 2, .oc_blocks = 2, .local_x = 8};
}

ConvTranspose2d::ConvTranspose2d(rt::Context& context, const ConvTranspose2dParams& p,
                                 std::optional<ConvTranspose2dTunables> tunables)
    : context_(context),
      in_channels_(p.in_channels),
      out_channels_(p.out_channels),
      tunables_(tunables.value_or(default_conv_transpose2d_tunables(context.device()))) {
  if (p.in_channels <= 0 || p.out_channels <= 0)
    throw std::invalid_argument("ConvTranspose2d: channel counts must be positive");
  if (p.weight.size() != static_cast<size_t>(p.in_channels) * p.out_channels * 4)
    throw std::invalid_argument("ConvTranspose2d: weight size is not in * out * 2 * 2");
  if (!p.bias.empty() && p.bias.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("ConvTranspose2d: bias size is not out_channels");
  if (p.batch_norm && p.batch_norm->weight.size() != static_cast<size_t>(p.out_channels))
    throw std::invalid_argument("ConvTranspose2d: BatchNorm size is not out_channels");
  if (tunables_.tile_w <= 0 || tunables_.oc_blocks <= 0 || tunables_.local_x <= 0)
    throw std::invalid_argument("ConvTranspose2d: tunables must be positive");
  if (!is_accumulator_width(tunables_.vector) ||
      (tunables_.vector == 16 && tunables_.oc_blocks % 2 != 0))
    throw std::invalid_argument("ConvTranspose2d: vector must be 8, or 16 with an even oc_blocks");

  const int ob_count = tunables_.oc_blocks;
  const int cin_blocks = (p.in_channels + kChannelBlock - 1) / kChannelBlock;
  const int cout_blocks = (p.out_channels + kChannelBlock - 1) / kChannelBlock;
  groups_ = (cout_blocks + ob_count - 1) / ob_count;
  const size_t padded_out = static_cast<size_t>(groups_) * ob_count * kChannelBlock;
  const FoldedEpilogue epilogue = fold_epilogue(p.out_channels, padded_out, p.bias, p.batch_norm);
  const std::vector<float>& scale = epilogue.scale;
  const std::vector<float>& shift = epilogue.shift;
  // [group][dy][cin_block][ci][dx][ob][lane]
  std::vector<float> packed(padded_out * static_cast<size_t>(cin_blocks) * kChannelBlock * 4, 0.0f);
  for (int ci = 0; ci < p.in_channels; ++ci)
    for (int co = 0; co < p.out_channels; ++co)
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const int block = co / kChannelBlock;
          const size_t g = static_cast<size_t>(block / ob_count);
          const size_t ob = static_cast<size_t>(block % ob_count);
          const size_t dst =
              ((((((g * 2 + static_cast<size_t>(dy)) * cin_blocks + ci / kChannelBlock) *
                      kChannelBlock +
                  ci % kChannelBlock) *
                     2 +
                 static_cast<size_t>(dx)) *
                    ob_count +
                ob) *
               kChannelBlock) +
              co % kChannelBlock;
          const size_t src = ((static_cast<size_t>(ci) * p.out_channels + co) * 2 + dy) * 2 + dx;
          packed[dst] = p.weight[src] * scale[static_cast<size_t>(co)];
        }
  auto& queue = context.queue();
  weight_ = rt::Buffer<float>(context, packed.size(), CL_MEM_READ_ONLY);
  weight_.write(queue, std::span<const float>(packed));
  shift_ = rt::Buffer<float>(context, shift.size(), CL_MEM_READ_ONLY);
  shift_.write(queue, std::span<const float>(shift));
  kernel_ = context.kernel("conv_transpose2d.cl", "conv_transpose2d",
                           rt::BuildOptions()
                               .define("TILE_W", tunables_.tile_w)
                               .define("OC_BLOCKS", ob_count)
                               .define("ACTIVATION", p.leaky_relu ? 1 : 0)
                               .define("ACC_VEC", tunables_.vector));
}

void ConvTranspose2d::run(const rt::Buffer<float>& input, int height, int width,
                          rt::Buffer<float>& output) {
  if (height <= 0 || width <= 0) throw std::invalid_argument("ConvTranspose2d::run: empty map");
  const FeatureMapShape in_shape{in_channels_, height, width};
  const FeatureMapShape out_shape = output_shape(height, width);
  if (input.size() < in_shape.padded_size() || output.size() < out_shape.padded_size())
    throw std::invalid_argument("ConvTranspose2d::run: buffer smaller than the CHW8 map");
  set_conv_args(kernel_, input, weight_, shift_, output, height, width, in_shape.channel_blocks(),
                out_shape.channel_blocks());
  const size_t tiles = (static_cast<size_t>(width) + static_cast<size_t>(tunables_.tile_w) - 1) /
                       static_cast<size_t>(tunables_.tile_w);
  const size_t local = static_cast<size_t>(tunables_.local_x);
  context_.enqueue(kernel_, "conv_transpose2d",
                   cl::NDRange(round_up(tiles, local), 2 * static_cast<size_t>(height),
                               static_cast<size_t>(groups_)),
                   cl::NDRange(local, 1, 1));
}

}  // namespace cn3d
