#include "host/ops/sparse_conv.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "host/ops/feature_map.h"
#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {
namespace {

// "0.00999999978f": the shortest text that gives the same float back in OpenCL C.
std::string float_literal(float value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.9gf", static_cast<double>(value));
  return text;
}

}  // namespace

SparseConvTuning sparse_conv_tuning(const rt::DeviceInfo& device) {
  SparseConvTuning t;
  if (device.gpu_tunables) {
    // One site per work-item, one channel block: many independent work-items, coalesced rows.
    t.sites_per_item = 1;
    t.max_blocks_per_item = 1;
    t.pair_tile = false;
    t.local_size = 64;
    return t;
  }
  // float16 on AVX-512: docs/sparse-encoder.md, "16-wide devices".
  t.vector = device.cpu_vector_width();
  return t;
}

SparseConv::SparseConv(rt::Context& context, const SparseConvShape& shape,
                       std::span<const float> weight, const BatchNorm& bn, std::string name)
    : SparseConv(context, shape, weight, bn, std::move(name),
                 sparse_conv_tuning(context.device())) {}

SparseConv::SparseConv(rt::Context& context, const SparseConvShape& shape,
                       std::span<const float> weight, const BatchNorm& bn, std::string name,
                       const SparseConvTuning& tuning)
    : context_(context), shape_(shape), name_(std::move(name)), tuning_(tuning) {
  if (shape.in_channels < 1 || shape.out_channels < 1 || shape.kernel_volume < 1 ||
      shape.in_stride < shape.in_channels || !std::isfinite(shape.leaky_slope))
    throw std::invalid_argument("SparseConv " + name_ + ": invalid shape");
  const size_t k = static_cast<size_t>(shape.kernel_volume);
  const size_t cin = static_cast<size_t>(shape.in_channels);
  const size_t cout = static_cast<size_t>(shape.out_channels);
  if (weight.size() != k * cin * cout)
    throw std::invalid_argument("SparseConv " + name_ + ": weight has " +
                                std::to_string(weight.size()) + " floats, expected " +
                                std::to_string(k * cin * cout) + " ([K][Cin][Cout])");
  if (bn.weight.size() != cout)
    throw std::invalid_argument("SparseConv " + name_ + ": BatchNorm has " +
                                std::to_string(bn.weight.size()) + " channels, expected " +
                                std::to_string(cout));
  const ChannelAffine affine = fold_batch_norm(bn);
  out_blocks_ = (shape.out_channels + 7) / 8;
  const size_t cpad = static_cast<size_t>(out_blocks_) * 8;
  // Repack once: [K][Cin][Cout] -> [K][Cin][Cout padded], scaled by the BN scale per output.
  std::vector<float> packed(k * cin * cpad, 0.0f);
  for (size_t o = 0; o < k; ++o)
    for (size_t i = 0; i < cin; ++i)
      for (size_t c = 0; c < cout; ++c)
        packed[(o * cin + i) * cpad + c] = weight[(o * cin + i) * cout + c] * affine.scale[c];
  std::vector<float> bias(cpad, 0.0f);
  for (size_t c = 0; c < cout; ++c) bias[c] = affine.shift[c];
  weights_ = rt::Buffer<float>(context, packed.size(), CL_MEM_READ_ONLY);
  bias_ = rt::Buffer<float>(context, bias.size(), CL_MEM_READ_ONLY);
  weights_.write(context.queue(), packed);
  bias_.write(context.queue(), bias);

  blocks_per_item_ = 1;
  for (int b = std::min(tuning_.max_blocks_per_item, out_blocks_); b >= 1; --b)
    if (out_blocks_ % b == 0) {
      blocks_per_item_ = b;
      break;
    }
  if (!is_accumulator_width(tuning_.vector))
    throw std::invalid_argument("SparseConv " + name_ + ": vector must be 8 or 16");
  vector_ = tuning_.vector == 16 && out_blocks_ % 2 == 0 && blocks_per_item_ % 2 == 0 ? 16 : 8;
  kernel_ = context.kernel("sparse_conv.cl", "sparse_conv",
                           rt::BuildOptions()
                               .define("CIN", shape.in_channels)
                               .define("IN_STRIDE", shape.in_stride)
                               .define("COUT8", out_blocks_)
                               .define("KVOL", shape.kernel_volume)
                               .define("SITES_PER_ITEM", tuning_.sites_per_item)
                               .define("BLOCKS_PER_ITEM", blocks_per_item_)
                               .define("PAIR_TILE", pair_tile() ? 1 : 0)
                               .define("ACC_VEC", vector_)
                               .define("LEAKY_SLOPE", float_literal(shape.leaky_slope)));
  rt::check(kernel_.setArg(3, weights_.cl()), "clSetKernelArg(weights)");
  rt::check(kernel_.setArg(4, bias_.cl()), "clSetKernelArg(bias)");
}

void SparseConv::run(const rt::Buffer<float>& in, int num_in, const rt::Buffer<int32_t>& neighbors,
                     int num_out, const rt::Buffer<float>& out) {
  const size_t n_in = static_cast<size_t>(num_in), n_out = static_cast<size_t>(num_out);
  if (num_in < 0 || num_out < 0 || in.size() < n_in * static_cast<size_t>(shape_.in_stride) ||
      neighbors.size() < n_out * static_cast<size_t>(shape_.kernel_volume) ||
      out.size() < n_out * static_cast<size_t>(out_stride()))
    throw std::invalid_argument("SparseConv " + name_ + "::run: buffers too small for " +
                                std::to_string(num_in) + " inputs, " + std::to_string(num_out) +
                                " outputs");
  if (num_out == 0) return;
  rt::check(kernel_.setArg(0, in.cl()), "clSetKernelArg(in)");
  rt::check(kernel_.setArg(1, neighbors.cl()), "clSetKernelArg(neighbors)");
  rt::check(kernel_.setArg(2, static_cast<cl_int>(num_out)), "clSetKernelArg(n_out)");
  rt::check(kernel_.setArg(5, out.cl()), "clSetKernelArg(out)");
  const size_t items = (n_out + static_cast<size_t>(tuning_.sites_per_item) - 1) /
                       static_cast<size_t>(tuning_.sites_per_item);
  const size_t groups = static_cast<size_t>(out_blocks_ / blocks_per_item_);
  context_.enqueue(kernel_, name_, cl::NDRange(round_up(items, tuning_.local_size), groups),
                   cl::NDRange(tuning_.local_size, 1));
}

}  // namespace cn3d
