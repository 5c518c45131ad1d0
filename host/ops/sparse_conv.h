// One sparse 3D conv layer of the encoder on the device (spec §2): BatchNorm folded into the
// weights and bias once at construction, LeakyReLU(0.01) fused, neighbour tables from
// host/sparse/rulebook. Rows of the output hold out_stride() floats (Cout rounded up to 8; the
// padding channels are exactly 0), which is the input row layout of the next layer.
#pragma once

#include <cstdint>
#include <span>
#include <string>

#include "host/ops/batch_norm.h"
#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d {

struct SparseConvShape {
  int in_channels = 0;
  int in_stride = 0;  // floats per input row, >= in_channels
  int out_channels = 0;
  int kernel_volume = 27;
  float leaky_slope = 0.01f;  // LeakyReLU slope after the folded BatchNorm (spec: 0.01)
};

// Per-device-type launch tunables (kernels/sparse_conv.cl defines).
struct SparseConvTuning {
  int sites_per_item = 16;
  int max_blocks_per_item = 8;  // float8 output blocks per work-item (largest divisor of Cout/8)
  bool pair_tile = true;        // used where vectors per item <= 4 (see SparseConv::pair_tile)
  size_t local_size = 4;        // fixed, so PoCL compiles each layer once
  // Accumulator width: 8, or 16 (two blocks per vector; taken where the blocks per row and per
  // work-item are even, else 8). Results are the same at either width.
  int vector = 8;
};
SparseConvTuning sparse_conv_tuning(const rt::DeviceInfo& device);

class SparseConv {
 public:
  // weight: the checkpoint tensor [kD, kH, kW, Cin, Cout] flattened (kernel_volume * Cin * Cout
  // floats, offset k = kd*kH*kW + kh*kW + kw); bn: the layer's BatchNorm (out_channels).
  // `name` labels the kernel in the profiler.
  SparseConv(rt::Context& context, const SparseConvShape& shape, std::span<const float> weight,
             const BatchNorm& bn, std::string name);
  SparseConv(rt::Context& context, const SparseConvShape& shape, std::span<const float> weight,
             const BatchNorm& bn, std::string name, const SparseConvTuning& tuning);

  const SparseConvShape& shape() const { return shape_; }
  int out_stride() const { return out_blocks_ * 8; }
  const std::string& name() const { return name_; }
  // Pairs of sites share weight loads only while their accumulators (2 x 4 vectors) fit the
  // 16 AVX2 (32 AVX-512) registers with room for the operands: docs/sparse-encoder.md.
  bool pair_tile() const { return tuning_.pair_tile && blocks_per_item_ * 8 / vector_ <= 4; }
  int vector_width() const { return vector_; }

  // Enqueues out[o] = leaky(sum_k W'[k] * in[neighbors[o][k]] + b') for o < num_out.
  // in: >= num_in * in_stride floats; neighbors: >= num_out * kernel_volume entries, each -1 or
  // < num_in; out: >= num_out * out_stride() floats. Sizes are checked (std::invalid_argument).
  void run(const rt::Buffer<float>& in, int num_in, const rt::Buffer<int32_t>& neighbors,
           int num_out, const rt::Buffer<float>& out);

 private:
  rt::Context& context_;
  SparseConvShape shape_;
  std::string name_;
  SparseConvTuning tuning_;
  int out_blocks_ = 0;
  int blocks_per_item_ = 0;
  int vector_ = 8;             // accumulator width (ACC_VEC, kernels/common.cl)
  rt::Buffer<float> weights_;  // [K][Cin][Cout padded]
  rt::Buffer<float> bias_;     // [Cout padded]
  cl::Kernel kernel_;
};

}  // namespace cn3d
