// Dense Conv2d (3x3 pad 1 or 1x1 pad 0, stride 1) on CHW8 feature maps, with bias, folded
// BatchNorm and LeakyReLU fused (spec §3, §4). Kernel: kernels/conv2d.cl; design and
// measurements: docs/conv2d.md.
#pragma once

#include <functional>
#include <initializer_list>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "host/ops/batch_norm.h"
#include "host/ops/feature_map.h"
#include "runtime/buffer.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace cn3d {

// Direct: kernels/conv2d.cl. Winograd F(m x m, 3x3), m = 2 or 4: kernels/winograd.cl (3x3 only;
// a 1x1 conv always runs direct).
enum class Conv2dAlgorithm { kDirect, kWinograd };

// Compile-time tunables of kernels/conv2d.cl and winograd.cl (see the #defines there).
struct Conv2dTunables {
  int tile_w = 4;     // output pixels (Winograd: tiles) per work-item
  int oc_blocks = 2;  // output channel blocks of 8 per work-item
  int local_x = 8;    // work-group size along the pixel-tile axis (fixed: one JIT per shape)
  Conv2dAlgorithm algorithm = Conv2dAlgorithm::kDirect;
  int winograd_tile = 2;  // Winograd output tile m (F(m x m, 3x3)): 2, 4 or 6
  // Winograd GEMM accumulator width: 8 floats (one channel block), or 16 (two blocks per
  // vector, for devices whose native float vector is 16 wide; needs an even oc_blocks).
  int gemm_vector = 8;
  // Winograd: the three passes run on bands of whole tile rows, each band's V and M at most
  // this many bytes (at least one tile row), so the scratch stays this small however large the
  // map (the hoped-for cache residency between the passes gained little: docs/conv2d.md);
  // 0: the whole map in one band.
  size_t winograd_band_bytes = 0;
};

// The CPU default of Conv2dTunables::winograd_band_bytes, in KiB (CN3D_WINOGRAD_BAND_KIB
// overrides it).
inline constexpr int kWinogradBandDefaultKiB = 8192;

// The per-device-type defaults: measured on PoCL for the CPU (docs/conv2d.md); the GPU row is
// a conventional starting point, not measured on this machine.
Conv2dTunables default_conv2d_tunables(const rt::DeviceInfo& device);

// One conv layer as stored in the checkpoint.
struct Conv2dParams {
  int in_channels = 0;
  int out_channels = 0;
  int kernel_size = 3;                  // 3 (pad 1) or 1 (pad 0)
  std::vector<float> weight;            // PyTorch layout [out][in][k][k]
  std::vector<float> bias;              // [out], or empty for no bias
  std::optional<BatchNorm> batch_norm;  // applied after the bias when present
  bool leaky_relu = false;              // LeakyReLU(0.01) last
  // Winograd: also build winograd.cl's fused head epilogue kernel into this conv's program, for
  // up to this many output channels per work-item (host/ops/head.h: Head::kOutChunk, the row
  // padding of the 1x1 weights it reads); 0, as for other convs, leaves it out, and so does the
  // direct path, so their programs stay as small to load (the direct head conv shares the
  // backbone's program).
  int head_epilogue_chunk = 0;
  // With head_epilogue_chunk: the output blocks {first, count} of each module the epilogue would
  // read. It can only run when each lies inside one output chunk (winograd_chunk_blocks(), known
  // once the tunables are resolved), so it is built only then (head_epilogue()).
  std::vector<std::pair<int, int>> head_epilogue_modules;
};

// Weights in the layout of kernels/conv2d.cl: [group][cin_block][ky][kx][ci 0..7][oc_blocks][8],
// zero for padding channels, with the BatchNorm scale folded in; shift = BN(bias) per output
// channel, padded to groups * oc_blocks * 8. Exposed for reuse and tests.
struct PackedConv2d {
  std::vector<float> weight;
  std::vector<float> shift;
  int groups = 0;
};
PackedConv2d pack_conv2d(const Conv2dParams& params, int oc_blocks);
// The Winograd F(tile x tile, 3x3) form of a 3x3 conv: U = G (scale * g) G^T
// (winograd_weight_transform) for each transform position xi, each in the 1x1 layout of
// pack_conv2d, one after another ([xi][group][cin_block][ci][oc_blocks][8]); shift as above.
// It writes every element of `weight` (winograd_weight_count elements), so that can be a mapped
// device buffer, and returns the shift and groups (its weight stays empty).
size_t winograd_weight_count(const Conv2dParams& params, int oc_blocks, int tile);
PackedConv2d pack_winograd(const Conv2dParams& params, int oc_blocks, int tile,
                           std::span<float> weight);

class Conv2d {
 public:
  // Validates the params, folds BN, repacks and uploads the weights once, builds the kernel.
  Conv2d(rt::Context& context, const Conv2dParams& params,
         std::optional<Conv2dTunables> tunables = std::nullopt);

  // input: CHW8 map of shape {in_channels, height, width}; output: CHW8 map of shape
  // {out_channels, height, width} (padding channels are written as exact zeros). Enqueues
  // only; results are ready once the queue has finished. Any height, width >= 1. The Winograd
  // path uses two scratch buffers shared with every other conv of the context
  // (rt::Context::scratch), sized by reserve() or else on the first run at a size (and again
  // only when a later run is larger), so steady-state runs allocate nothing.
  void run(const rt::Buffer<float>& input, int height, int width, rt::Buffer<float>& output);
  // One chunk of one band of the Winograd path: M ([positions][m_blocks][band tiles][8]) holds
  // the output blocks first_block .. first_block + blocks - 1 of the band of tile rows
  // band_row0 .. band_row0 + band_rows - 1.
  struct WinogradChunk {
    const rt::Buffer<float>& m;
    int m_blocks, first_block, blocks, band_row0, band_rows;
    size_t tiles_w;
  };
  // Winograd only (winograd()): run()'s input transform and GEMM, with `epilogue` enqueued in
  // place of the output transform for each chunk of each band (before the next GEMM reuses M):
  // for ops that consume the conv's output tile by tile and never need the whole map
  // (host/ops/head.h). Outputs blocks always start a chunk at multiples of
  // winograd_chunk_blocks().
  void run_winograd(const rt::Buffer<float>& input, int height, int width,
                    const std::function<void(const WinogradChunk&)>& epilogue);
  bool winograd() const { return winograd_; }
  int winograd_chunk_blocks() const;
  // Whether the program holds the head's fused epilogue (Conv2dParams::head_epilogue_chunk).
  bool head_epilogue() const { return head_epilogue_; }
  // The folded bias / BatchNorm shift per output channel (padded to whole groups).
  const rt::Buffer<float>& shift() const { return shift_; }
  // Another kernel of this conv's program (the same source and options, so nothing more to
  // build), e.g. a fused epilogue of winograd.cl; and the local size its pixel-tile axis uses.
  cl::Kernel program_kernel(const char* name) const;
  size_t local_x() const { return static_cast<size_t>(tunables_.local_x); }

  // Sizes the shared Winograd scratch for maps up to height x width now (at model load) instead
  // of on the first run; no-op for the direct path. Returns the bytes this conv needs.
  size_t reserve(int height, int width);

  FeatureMapShape output_shape(int height, int width) const {
    return {out_channels_, height, width};
  }
  int in_channels() const { return in_channels_; }
  int out_channels() const { return out_channels_; }
  int kernel_size() const { return kernel_size_; }
  const Conv2dTunables& tunables() const { return tunables_; }
  // Output channels per pass of the Winograd GEMM + output transform (bounds its scratch M).
  static constexpr int kWinogradChunkChannels = 128;
  // Multiply-adds x 2 of one run at this size (direct convolution, unpadded channels).
  double flops(int height, int width) const;
  // Rows of one output tile (Winograd: m of F(m x m, 3x3); direct: 1). A map cut into row
  // strips that start on multiples of it gives bit-identical results (host/ops/head.h).
  int output_tile_rows() const { return winograd_ ? tunables_.winograd_tile : 1; }

 private:
  rt::Context& context_;
  int in_channels_;
  int out_channels_;
  int kernel_size_;
  Conv2dTunables tunables_;
  int groups_;
  rt::Buffer<float> weight_;
  rt::Buffer<float> shift_;
  cl::Kernel kernel_;
  // Winograd only.
  struct WinogradPlan {
    int chunk_groups, m_blocks;
    size_t positions;  // transform positions xi: (m + 2)^2
    size_t tiles_w, tiles_h;
    size_t band_rows;       // tile rows per band (the last band may have fewer)
    size_t v_size, m_size;  // floats of V and M for one band
  };
  WinogradPlan winograd_plan(int height, int width) const;
  // run()'s Winograd path: run_winograd with the output transform as the epilogue.
  void run_winograd_output(const rt::Buffer<float>& input, int height, int width,
                           rt::Buffer<float>& output);
  bool winograd_ = false;
  bool head_epilogue_ = false;
  rt::BuildOptions options_;
  cl::Kernel input_kernel_;
  cl::Kernel output_kernel_;
  // The shared scratch, at least this plan's size (allocating only if it is larger).
  rt::Buffer<float> scratch_v(const WinogradPlan& plan);
  rt::Buffer<float> scratch_m(const WinogradPlan& plan);
};

// The Winograd F(m x m, 3x3) weight transform U = G g G^T of a [out][in][3][3] weight, computed
// in double: [(m + 2)^2][out][in] (xi = (m + 2) * row + col of the transform). m = 2, 4 or 6.
std::vector<float> winograd_weight_transform(const std::vector<float>& weight, int out_channels,
                                             int in_channels, int tile = 2);

}  // namespace cn3d
