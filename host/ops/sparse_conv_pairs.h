// The per-offset pair-list form of a sparse conv (kernels/sparse_conv_pairs.cl): one launch per
// kernel offset over that offset's (input, output) pairs. Not used by the detector, whose
// SparseConv reads a neighbour table; bench/sparse_encoder_bench measures this layout against
// it and tests/sparse_conv_test checks it against the reference, both through this class.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d {

class SparseConvPairLists {
 public:
  // neighbors: [num_out][kernel_volume] input rows (-1: none), the neighbour table's layout;
  // weight: [kernel_volume][in_channels][out_channels]. Builds and uploads each offset's pair
  // list and its weights padded to whole blocks of 8 output channels; offsets with no pair are
  // left out.
  SparseConvPairLists(rt::Context& context, std::span<const int32_t> neighbors, int num_out,
                      int kernel_volume, int in_channels, int in_stride, int out_channels,
                      std::span<const float> weight, int sites_per_item = 16);

  // out[o] += sum over offsets of in[i] * W[k] for each pair (i, o): out ([num_out][Cout
  // rounded up to 8]) must hold the bias (or zeros) beforehand. Enqueues only.
  void enqueue(const rt::Buffer<float>& in, rt::Buffer<float>& out);

  int out_stride() const { return out_blocks_ * 8; }

 private:
  rt::Context& context_;
  int out_blocks_;
  size_t sites_per_item_;
  cl::Kernel kernel_;
  std::vector<rt::Buffer<cl_int2>> pairs_;
  std::vector<rt::Buffer<float>> weights_;
};

}  // namespace cn3d
