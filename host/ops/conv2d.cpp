#include "host/ops/conv2d.h"

#include <algorithm>
#include <exception>
#include <span>
#include <stdexcept>
#include <string>
#include <thread>

#include "host/ops/conv_common.h"
#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

namespace {

// F(4,3) on Intel's 16-wide devices, else F(6,3) (why: default_conv2d_tunables), unless the
// device says otherwise (CN3D_WINOGRAD_TILE).
int default_winograd_tile(const rt::DeviceInfo& device, int vector) {
  if (device.winograd_tile != 0) return device.winograd_tile;
  const bool intel = device.vendor.find("Intel") != std::string::npos;
  return vector == 16 && intel ? 4 : 6;
}

}  // namespace

Conv2dTunables default_conv2d_tunables(const rt::DeviceInfo& device) {
  // GPU: direct, fewer registers per work-item and more work-items (a conventional starting
  // point; not measured here). CPU (PoCL): Winograd with 2 tiles x 32 channels per GEMM
  // work-item; F(4x4, 3x3) measured 1.74x F(2x2, 3x3) per CPU-second at 128 -> 128 (which was
  // ~1.9x the best direct tile), with the end-to-end parity against the reference within its
  // tolerances on every config (docs/conv2d.md); a 1x1 conv runs direct with the same tile.
  // F(6x6, 3x3) is the default but on Intel's 16-wide (AVX-512) devices: its 1.27x fewer
  // multiplies made the head's convs 6-16% and the whole detector ~10% faster on the issue's
  // Zen 3 (8-wide), and its convs 1.2-1.35x faster on a 16-wide Zen 5, within the same parity
  // tolerances; on the AVX-512 Xeon its transforms took twice F(4,3)'s time (the head conv
  // 0.83x, the detector level), so Intel's 16-wide devices keep F(4,3), with half the transform
  // error (docs/conv2d.md, "F(6x6, 3x3)").
  // Where the device's native float vector is 16 wide (PoCL on AVX-512), the GEMM takes 2 tiles
  // x 64 channels in float16 accumulators: 1.2-1.25x the float8 tile's speed per CPU-second
  // there (docs/conv2d.md); on 8-wide devices that tile would need twice their 16 registers.
  // Bands of kWinogradBandDefaultKiB of V and M bound the Winograd scratch (8 MiB instead of
  // ~117 MB for the code form), at the same speed (docs/conv2d.md, "Bands of tile rows").
  if (device.gpu_tunables) return {.tile_w = 2, .oc_blocks = 1, .local_x = 32};
  const int vector = device.cpu_vector_width();
  const int band_kib =
      device.winograd_band_kib >= 0 ? device.winograd_band_kib : kWinogradBandDefaultKiB;
  return {.tile_w = 2,
          .oc_blocks = vector == 16 ? 8 : 4,
          .local_x = 8,
          .algorithm = Conv2dAlgorithm::kWinograd,
          .winograd_tile = default_winograd_tile(device, vector),
          .gemm_vector = vector,
          .winograd_band_bytes = static_cast<size_t>(band_kib) * 1024};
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

// What both packings share: the output groups of oc_blocks channel blocks, and the folded
// bias/BatchNorm (its shift goes to `packed`; the scale is returned for the weights).
struct PackedGroups {
  PackedConv2d packed;
  size_t padded_out;  // output channels, padded to whole groups
  std::vector<float> scale;
};
// Output groups of oc_blocks channel blocks, after validating the params.
int output_groups(const Conv2dParams& p, int oc_blocks, const char* what) {
  validate(p);
  if (oc_blocks <= 0)
    throw std::invalid_argument(std::string(what) + ": oc_blocks must be positive");
  const int cout_blocks = (p.out_channels + kChannelBlock - 1) / kChannelBlock;
  return (cout_blocks + oc_blocks - 1) / oc_blocks;
}

PackedGroups pack_groups(const Conv2dParams& p, int oc_blocks, const char* what) {
  PackedGroups out;
  out.packed.groups = output_groups(p, oc_blocks, what);
  out.padded_out = static_cast<size_t>(out.packed.groups) * oc_blocks * kChannelBlock;
  FoldedEpilogue epilogue = fold_epilogue(p.out_channels, out.padded_out, p.bias, p.batch_norm);
  out.packed.shift = std::move(epilogue.shift);
  out.scale = std::move(epilogue.scale);
  return out;
}

}  // namespace

PackedConv2d pack_conv2d(const Conv2dParams& p, int oc_blocks) {
  auto [packed, padded_out, scale] = pack_groups(p, oc_blocks, "pack_conv2d");
  const int k = p.kernel_size;
  const int cin_blocks = (p.in_channels + kChannelBlock - 1) / kChannelBlock;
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

namespace {

// G of F(2, 3) and of F(4, 3) (interpolation points 0, +-1, +-2 and infinity), matching the
// B^T and A^T written out in kernels/winograd.cl; F(6, 3)'s below.
constexpr double kG2[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
constexpr double kG4[6][3] = {{1.0 / 4, 0, 0},
                              {-1.0 / 6, -1.0 / 6, -1.0 / 6},
                              {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                              {1.0 / 24, 1.0 / 12, 1.0 / 6},
                              {1.0 / 24, -1.0 / 12, 1.0 / 6},
                              {0, 0, 1}};
// F(6, 3): points 0, +-1, +-2, +-1/2 and infinity.
constexpr double kG6[8][3] = {{1, 0, 0},
                              {-2.0 / 9, -2.0 / 9, -2.0 / 9},
                              {-2.0 / 9, 2.0 / 9, -2.0 / 9},
                              {1.0 / 90, 1.0 / 45, 2.0 / 45},
                              {1.0 / 90, -1.0 / 45, 2.0 / 45},
                              {32.0 / 45, 16.0 / 45, 8.0 / 45},
                              {32.0 / 45, -16.0 / 45, 8.0 / 45},
                              {0, 0, 1}};

void check_winograd_tile(int tile) {
  if (tile != 2 && tile != 4 && tile != 6)
    throw std::invalid_argument("winograd_weight_transform: tile must be 2, 4 or 6");
}

template <int kTile>
constexpr const auto& winograd_g_matrix() {
  if constexpr (kTile == 2)
    return kG2;
  else if constexpr (kTile == 4)
    return kG4;
  else
    return kG6;
}

// u[xi] = (G g G^T)[xi] of one 3x3 kernel g, in double, for the alpha x alpha positions of
// F(kTile x kTile, 3x3). A compile-time tile lets the compiler unroll and fold G's zeros.
template <int kTile>
void transform_kernel(const float* g, float* u) {
  constexpr int alpha = kTile + 2;
  const auto& G = winograd_g_matrix<kTile>();
  double gg[alpha][3];  // G g
  for (int i = 0; i < alpha; ++i)
    for (int j = 0; j < 3; ++j) gg[i][j] = G[i][0] * g[j] + G[i][1] * g[3 + j] + G[i][2] * g[6 + j];
  for (int i = 0; i < alpha; ++i)
    for (int j = 0; j < alpha; ++j)  // (G g) G^T
      u[i * alpha + j] =
          static_cast<float>(gg[i][0] * G[j][0] + gg[i][1] * G[j][1] + gg[i][2] * G[j][2]);
}

// The transform of `tile` as a function pointer (checked once, outside the loops).
using KernelTransform = void (*)(const float*, float*);
KernelTransform kernel_transform(int tile) {
  check_winograd_tile(tile);
  return tile == 2 ? transform_kernel<2> : tile == 4 ? transform_kernel<4> : transform_kernel<6>;
}

// body(first, last) over [0, count), on two threads when `split`: at model load the weight
// transform is the largest host step of the Winograd convs (the Split head's 128 -> 768 is
// 98,304 kernels). Each element is computed the same way by either thread.
template <typename Body>
void split_over_two_threads(size_t count, bool split, const Body& body) {
  if (!split || count < 2) {
    body(size_t{0}, count);
    return;
  }
  // Either half's exception comes out here, after both halves stopped (never std::terminate).
  std::exception_ptr upper_error;
  std::thread upper([&] {
    try {
      body(count / 2, count);
    } catch (...) {
      upper_error = std::current_exception();
    }
  });
  try {
    body(size_t{0}, count / 2);
  } catch (...) {
    upper.join();
    throw;
  }
  upper.join();
  if (upper_error) std::rethrow_exception(upper_error);
}

// Elements per transform position of the packed Winograd weights.
size_t winograd_plane_size(const Conv2dParams& p, size_t padded_out) {
  const int cin_blocks = (p.in_channels + kChannelBlock - 1) / kChannelBlock;
  return padded_out * static_cast<size_t>(cin_blocks) * kChannelBlock;
}

void check_winograd_params(const Conv2dParams& p, int tile, const char* what) {
  if (p.kernel_size != 3) throw std::invalid_argument(std::string(what) + ": the conv must be 3x3");
  check_winograd_tile(tile);
}

}  // namespace

size_t winograd_weight_count(const Conv2dParams& p, int oc_blocks, int tile) {
  const size_t padded_out =
      static_cast<size_t>(output_groups(p, oc_blocks, "winograd_weight_count")) * oc_blocks *
      kChannelBlock;
  check_winograd_params(p, tile, "winograd_weight_count");
  return static_cast<size_t>((tile + 2) * (tile + 2)) * winograd_plane_size(p, padded_out);
}

PackedConv2d pack_winograd(const Conv2dParams& p, int oc_blocks, int tile,
                           std::span<float> weight) {
  auto [packed, padded_out, scale] = pack_groups(p, oc_blocks, "pack_winograd");
  check_winograd_params(p, tile, "pack_winograd");
  const KernelTransform transform = kernel_transform(tile);
  const int positions = (tile + 2) * (tile + 2);
  const int cin_blocks = (p.in_channels + kChannelBlock - 1) / kChannelBlock;
  // U = G (scale * g) G^T per transform position xi, each in the 1x1 layout of pack_conv2d
  // ([group][cin_block][ci][oc_blocks][8]). Each input channel's run of a group's output
  // channels is transformed into a small staging block, then copied out as one contiguous run
  // per position. Storing each kernel's positions straight into their planes took 1.6-1.8x as
  // long (128 -> 768 on two threads: 35 and 66 ms for F(4,3) and F(6,3), now 23 and 36 ms,
  // page faults included), most likely because the planes lie a multiple of 4 KiB apart, so
  // the 36 or 64 stores of each kernel all map to one L1 set.
  const size_t per_xi = winograd_plane_size(p, padded_out);
  if (weight.size() != static_cast<size_t>(positions) * per_xi)
    throw std::invalid_argument("pack_winograd: the weight span is not winograd_weight_count");
  // Every element is written once, padding included (the span may be mapped device memory: on
  // PoCL a separate zero fill first would take its page faults on one thread).
  const size_t group_channels = static_cast<size_t>(oc_blocks) * kChannelBlock;
  const auto out_channels = static_cast<size_t>(p.out_channels);
  const int padded_in = cin_blocks * kChannelBlock;
  const auto pack = [&](size_t first_group, size_t last_group) {
    std::vector<float> staged(static_cast<size_t>(positions) * group_channels);
    float g[9], u[64];
    for (size_t group = first_group; group < last_group; ++group) {
      const size_t first_co = group * group_channels;  // < out_channels: groups cover them
      const size_t run = std::min(group_channels, out_channels - first_co);
      for (int ci = 0; ci < padded_in; ++ci) {
        // Zero where no output channel writes: past the group's last real output channel (the
        // previous group's values would be there), and all of a padding input channel.
        if (ci == 0 || ci == p.in_channels) std::fill(staged.begin(), staged.end(), 0.0f);
        for (size_t oc = 0; ci < p.in_channels && oc < run; ++oc) {
          const size_t co = first_co + oc;
          const float* w = p.weight.data() + (co * static_cast<size_t>(p.in_channels) + ci) * 9;
          for (int k = 0; k < 9; ++k) g[k] = w[k] * scale[co];
          transform(g, u);
          for (int xi = 0; xi < positions; ++xi) staged[xi * group_channels + oc] = u[xi];
        }
        // [group][cin_block][ci in block] is [group][ci] with cin_blocks * 8 channels per group
        const size_t dst = (group * static_cast<size_t>(padded_in) + ci) * group_channels;
        for (int xi = 0; xi < positions; ++xi)
          std::copy_n(staged.begin() + static_cast<ptrdiff_t>(xi * group_channels), group_channels,
                      weight.begin() + static_cast<ptrdiff_t>(xi * per_xi + dst));
      }
    }
  };
  split_over_two_threads(
      static_cast<size_t>(packed.groups),
      static_cast<size_t>(p.out_channels) * static_cast<size_t>(p.in_channels) >= 16384, pack);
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
  if (tunables_.winograd_tile != 2 && tunables_.winograd_tile != 4 && tunables_.winograd_tile != 6)
    throw std::invalid_argument("Conv2d: winograd_tile must be 2, 4 or 6, not " +
                                std::to_string(tunables_.winograd_tile));
  if (!is_accumulator_width(tunables_.gemm_vector))
    throw std::invalid_argument("Conv2d: gemm_vector must be 8 or 16, not " +
                                std::to_string(tunables_.gemm_vector));
  // A conv narrower than the tile gets fewer blocks per work-item rather than padding blocks
  // computed and dropped (the 27-channel offset conv under a 64-channel tile); every output
  // still sums its terms in the same order, so the results do not change.
  tunables_.oc_blocks =
      std::min(tunables_.oc_blocks, (out_channels_ + kChannelBlock - 1) / kChannelBlock);
  if (tunables_.oc_blocks % 2 != 0) tunables_.gemm_vector = 8;
  winograd_ = tunables_.algorithm == Conv2dAlgorithm::kWinograd && kernel_size_ == 3;
  auto& queue = context.queue();
  PackedConv2d packed;
  if (winograd_) {
    // Packed straight into the mapped buffer: the Winograd weights are most of a model's (tens
    // of MB), and a host copy then an upload took a third of prepare's CPU in page faults and
    // copying on PoCL, where the mapped memory is the device's own.
    const int oc_blocks = tunables_.oc_blocks, tile = tunables_.winograd_tile;
    weight_ = rt::Buffer<float>(context, winograd_weight_count(params, oc_blocks, tile),
                                CL_MEM_READ_ONLY);
    weight_.write_mapped(queue, [&](std::span<float> weight) {
      packed = pack_winograd(params, oc_blocks, tile, weight);
    });
  } else {
    packed = pack_conv2d(params, tunables_.oc_blocks);
    weight_ = rt::Buffer<float>(context, packed.weight.size(), CL_MEM_READ_ONLY);
    weight_.write(queue, std::span<const float>(packed.weight));
  }
  groups_ = packed.groups;
  shift_ = rt::Buffer<float>(context, packed.shift.size(), CL_MEM_READ_ONLY);
  shift_.write(queue, std::span<const float>(packed.shift));
  options_ = rt::BuildOptions()
                 .define("KSIZE", kernel_size_)
                 .define("TILE_W", tunables_.tile_w)
                 .define("OC_BLOCKS", tunables_.oc_blocks)
                 .define("ACTIVATION", params.leaky_relu ? 1 : 0)
                 .define("WINO_M", tunables_.winograd_tile)
                 .define("ACC_VEC", tunables_.gemm_vector);
  if (params.head_epilogue_chunk > 0 && winograd_) {
    const int chunk = winograd_chunk_blocks();
    head_epilogue_ = std::all_of(
        params.head_epilogue_modules.begin(), params.head_epilogue_modules.end(),
        [&](std::pair<int, int> m) { return m.first / chunk == (m.first + m.second - 1) / chunk; });
  }
  if (head_epilogue_)
    options_.define("HEAD_EPILOGUE", 1).define("HEAD_MAX_CHUNK", params.head_epilogue_chunk);
  if (winograd_) {
    input_kernel_ = context.kernel("winograd.cl", "winograd_input", options_);
    kernel_ = context.kernel("winograd.cl", "winograd_gemm", options_);
    output_kernel_ = context.kernel("winograd.cl", "winograd_output", options_);
  } else {
    kernel_ = context.kernel("conv2d.cl", "conv2d", options_);
  }
}

std::vector<float> winograd_weight_transform(const std::vector<float>& weight, int out_channels,
                                             int in_channels, int tile) {
  const KernelTransform transform = kernel_transform(tile);
  const int positions = (tile + 2) * (tile + 2);
  const size_t per_xi = static_cast<size_t>(out_channels) * static_cast<size_t>(in_channels);
  if (weight.size() != per_xi * 9)
    throw std::invalid_argument("winograd_weight_transform: weight is not [out][in][3][3]");
  std::vector<float> u(static_cast<size_t>(positions) * per_xi);
  split_over_two_threads(per_xi, per_xi >= 16384, [&](size_t first, size_t last) {
    float one[64];
    for (size_t pair = first; pair < last; ++pair) {  // (co, ci) pairs, in [out][in] order
      transform(weight.data() + pair * 9, one);
      for (int xi = 0; xi < positions; ++xi) u[static_cast<size_t>(xi) * per_xi + pair] = one[xi];
    }
  });
  return u;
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
  if (winograd_) {
    run_winograd_output(input, height, width, output);
    return;
  }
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

Conv2d::WinogradPlan Conv2d::winograd_plan(int height, int width) const {
  // The GEMM and the output transform run in chunks of at most kWinogradChunkChannels output
  // channels, so M stays (m+2)^2 x 128 channels x tiles however wide the conv (Split head: 768).
  WinogradPlan plan{};
  plan.chunk_groups = winograd_chunk_blocks() / tunables_.oc_blocks;
  plan.m_blocks = std::min(plan.chunk_groups, groups_) * tunables_.oc_blocks;
  const int m = tunables_.winograd_tile;
  plan.positions = static_cast<size_t>((m + 2) * (m + 2));
  plan.tiles_w = static_cast<size_t>((width + m - 1) / m);
  plan.tiles_h = static_cast<size_t>((height + m - 1) / m);
  const size_t cin_blocks =
      static_cast<size_t>(FeatureMapShape{in_channels_, 1, 1}.channel_blocks());
  const size_t v_per_tile = plan.positions * cin_blocks * kChannelBlock;
  const size_t m_per_tile = plan.positions * static_cast<size_t>(plan.m_blocks) * kChannelBlock;
  // Tile rows per band within the budget (at least one), then spread evenly over the bands.
  const size_t row_bytes = (v_per_tile + m_per_tile) * plan.tiles_w * sizeof(float);
  plan.band_rows =
      tunables_.winograd_band_bytes == 0
          ? plan.tiles_h
          : std::clamp<size_t>(tunables_.winograd_band_bytes / row_bytes, 1, plan.tiles_h);
  const size_t bands = (plan.tiles_h + plan.band_rows - 1) / plan.band_rows;
  plan.band_rows = (plan.tiles_h + bands - 1) / bands;
  const size_t band_tiles = plan.band_rows * plan.tiles_w;
  plan.v_size = band_tiles * v_per_tile;
  plan.m_size = band_tiles * m_per_tile;
  return plan;
}

size_t Conv2d::reserve(int height, int width) {
  if (!winograd_) return 0;
  if (height <= 0 || width <= 0) throw std::invalid_argument("Conv2d::reserve: empty map");
  const WinogradPlan plan = winograd_plan(height, width);
  return scratch_v(plan).bytes() + scratch_m(plan).bytes();
}

rt::Buffer<float> Conv2d::scratch_v(const WinogradPlan& plan) {
  return {context_.scratch("winograd_v", plan.v_size * sizeof(float)), plan.v_size};
}

rt::Buffer<float> Conv2d::scratch_m(const WinogradPlan& plan) {
  return {context_.scratch("winograd_m", plan.m_size * sizeof(float)), plan.m_size};
}

int Conv2d::winograd_chunk_blocks() const {
  // Whole output groups of the GEMM, at most kWinogradChunkChannels (at least one group).
  return std::max(1, kWinogradChunkChannels / (tunables_.oc_blocks * kChannelBlock)) *
         tunables_.oc_blocks;
}

cl::Kernel Conv2d::program_kernel(const char* name) const {
  return context_.kernel(winograd_ ? "winograd.cl" : "conv2d.cl", name, options_);
}

void Conv2d::run_winograd(const rt::Buffer<float>& input, int height, int width,
                          const std::function<void(const WinogradChunk&)>& epilogue) {
  if (!winograd_) throw std::logic_error("Conv2d::run_winograd: not a Winograd conv");
  if (height <= 0 || width <= 0) throw std::invalid_argument("Conv2d::run_winograd: empty map");
  const FeatureMapShape in_shape{in_channels_, height, width};
  if (input.size() < in_shape.padded_size())
    throw std::invalid_argument("Conv2d::run_winograd: input smaller than the CHW8 map");
  const int cin_blocks = in_shape.channel_blocks();
  const int cout_blocks = output_shape(height, width).channel_blocks();
  const WinogradPlan plan = winograd_plan(height, width);
  const rt::Buffer<float> v = scratch_v(plan), m = scratch_m(plan);
  const int chunk_groups = plan.chunk_groups;
  const size_t tiles_w = plan.tiles_w, tiles_h = plan.tiles_h;
  const size_t local = static_cast<size_t>(tunables_.local_x);

  rt::check(input_kernel_.setArg(0, input.cl()), "clSetKernelArg(input)");
  rt::check(input_kernel_.setArg(1, v.cl()), "clSetKernelArg(v)");
  rt::check(input_kernel_.setArg(2, static_cast<cl_int>(height)), "clSetKernelArg(height)");
  rt::check(input_kernel_.setArg(3, static_cast<cl_int>(width)), "clSetKernelArg(width)");
  rt::check(input_kernel_.setArg(4, static_cast<cl_int>(cin_blocks)), "clSetKernelArg(cin)");
  rt::check(kernel_.setArg(0, v.cl()), "clSetKernelArg(v)");
  rt::check(kernel_.setArg(1, weight_.cl()), "clSetKernelArg(u)");
  rt::check(kernel_.setArg(2, m.cl()), "clSetKernelArg(m)");
  rt::check(kernel_.setArg(4, static_cast<cl_int>(cin_blocks)), "clSetKernelArg(cin)");
  rt::check(kernel_.setArg(5, static_cast<cl_int>(groups_)), "clSetKernelArg(groups)");
  rt::check(kernel_.setArg(7, static_cast<cl_int>(plan.m_blocks)), "clSetKernelArg(m_blocks)");
  // Each band's V is made, multiplied into M chunk by chunk and consumed by the epilogue before
  // the next band reuses the same scratch; every tile sums the same terms in any banding.
  for (size_t row0 = 0; row0 < tiles_h; row0 += plan.band_rows) {
    const size_t rows = std::min(plan.band_rows, tiles_h - row0), tiles = rows * tiles_w;
    rt::check(input_kernel_.setArg(5, static_cast<cl_int>(row0)), "clSetKernelArg(band_row0)");
    rt::check(input_kernel_.setArg(6, static_cast<cl_int>(rows)), "clSetKernelArg(band_rows)");
    context_.enqueue(input_kernel_, "winograd_input",
                     cl::NDRange(round_up(tiles_w, local), rows, static_cast<size_t>(cin_blocks)),
                     cl::NDRange(local, 1, 1));
    rt::check(kernel_.setArg(3, static_cast<cl_int>(tiles)), "clSetKernelArg(tiles)");
    const size_t tile_groups =
        (tiles + static_cast<size_t>(tunables_.tile_w) - 1) / static_cast<size_t>(tunables_.tile_w);
    for (int first = 0; first < groups_; first += chunk_groups) {
      const int count = std::min(chunk_groups, groups_ - first);
      const int first_block = first * tunables_.oc_blocks;
      const int blocks = std::min(count * tunables_.oc_blocks, cout_blocks - first_block);
      rt::check(kernel_.setArg(6, static_cast<cl_int>(first)), "clSetKernelArg(group_offset)");
      context_.enqueue(
          kernel_, "winograd_gemm",
          cl::NDRange(static_cast<size_t>(count), round_up(tile_groups, local), plan.positions),
          cl::NDRange(1, local, 1));
      epilogue(WinogradChunk{m, plan.m_blocks, first_block, blocks, static_cast<int>(row0),
                             static_cast<int>(rows), tiles_w});
    }
  }
}

void Conv2d::run_winograd_output(const rt::Buffer<float>& input, int height, int width,
                                 rt::Buffer<float>& output) {
  const size_t local = static_cast<size_t>(tunables_.local_x);
  rt::check(output_kernel_.setArg(1, shift_.cl()), "clSetKernelArg(shift)");
  rt::check(output_kernel_.setArg(2, output.cl()), "clSetKernelArg(output)");
  rt::check(output_kernel_.setArg(3, static_cast<cl_int>(height)), "clSetKernelArg(height)");
  rt::check(output_kernel_.setArg(4, static_cast<cl_int>(width)), "clSetKernelArg(width)");
  run_winograd(input, height, width, [&](const WinogradChunk& chunk) {
    rt::check(output_kernel_.setArg(0, chunk.m.cl()), "clSetKernelArg(m)");
    rt::check(output_kernel_.setArg(5, static_cast<cl_int>(chunk.m_blocks)),
              "clSetKernelArg(m_blocks)");
    rt::check(output_kernel_.setArg(6, static_cast<cl_int>(chunk.first_block)),
              "clSetKernelArg(block_offset)");
    rt::check(output_kernel_.setArg(7, static_cast<cl_int>(chunk.band_row0)),
              "clSetKernelArg(band_row0)");
    rt::check(output_kernel_.setArg(8, static_cast<cl_int>(chunk.band_rows)),
              "clSetKernelArg(band_rows)");
    context_.enqueue(
        output_kernel_, "winograd_output",
        cl::NDRange(round_up(chunk.tiles_w, local), static_cast<size_t>(chunk.band_rows),
                    static_cast<size_t>(chunk.blocks)),
        cl::NDRange(local, 1, 1));
  });
}

}  // namespace cn3d
