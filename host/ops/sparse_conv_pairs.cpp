#include "host/ops/sparse_conv_pairs.h"

#include <stdexcept>

#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

SparseConvPairLists::SparseConvPairLists(rt::Context& context, std::span<const int32_t> neighbors,
                                         int num_out, int kernel_volume, int in_channels,
                                         int in_stride, int out_channels,
                                         std::span<const float> weight, int sites_per_item)
    : context_(context),
      out_blocks_((out_channels + 7) / 8),
      sites_per_item_(static_cast<size_t>(sites_per_item)) {
  const auto volume = static_cast<size_t>(kernel_volume), cin = static_cast<size_t>(in_channels),
             cout = static_cast<size_t>(out_channels), padded = static_cast<size_t>(out_stride());
  if (num_out < 0 || kernel_volume <= 0 || in_channels <= 0 || out_channels <= 0 ||
      in_stride < in_channels || sites_per_item <= 0)
    throw std::invalid_argument("SparseConvPairLists: bad shape");
  if (neighbors.size() != static_cast<size_t>(num_out) * volume)
    throw std::invalid_argument("SparseConvPairLists: neighbors is not [num_out][kernel_volume]");
  if (weight.size() != volume * cin * cout)
    throw std::invalid_argument("SparseConvPairLists: weight is not [volume][in][out]");
  kernel_ = context.kernel("sparse_conv_pairs.cl", "sparse_conv_offset",
                           rt::BuildOptions()
                               .define("CIN", in_channels)
                               .define("IN_STRIDE", in_stride)
                               .define("COUT8", out_blocks_)
                               .define("SITES_PER_ITEM", sites_per_item));
  for (size_t k = 0; k < volume; ++k) {
    std::vector<cl_int2> pairs;
    for (size_t o = 0; o < static_cast<size_t>(num_out); ++o)
      if (const int32_t i = neighbors[o * volume + k]; i >= 0)
        pairs.push_back(cl_int2{{i, static_cast<cl_int>(o)}});
    if (pairs.empty()) continue;
    std::vector<float> wk(cin * padded, 0.0f);
    for (size_t ci = 0; ci < cin; ++ci)
      for (size_t co = 0; co < cout; ++co)
        wk[ci * padded + co] = weight[(k * cin + ci) * cout + co];
    pairs_.emplace_back(context, pairs.size());
    pairs_.back().write(context.queue(), std::span<const cl_int2>(pairs));
    weights_.emplace_back(context, wk.size());
    weights_.back().write(context.queue(), std::span<const float>(wk));
  }
}

void SparseConvPairLists::enqueue(const rt::Buffer<float>& in, rt::Buffer<float>& out) {
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const size_t count = pairs_[k].size();
    rt::check(kernel_.setArg(0, in.cl()), "clSetKernelArg(in)");
    rt::check(kernel_.setArg(1, pairs_[k].cl()), "clSetKernelArg(pairs)");
    rt::check(kernel_.setArg(2, static_cast<cl_int>(count)), "clSetKernelArg(n_pairs)");
    rt::check(kernel_.setArg(3, weights_[k].cl()), "clSetKernelArg(wk)");
    rt::check(kernel_.setArg(4, out.cl()), "clSetKernelArg(out)");
    context_.enqueue(kernel_, "sparse_conv_offset",
                     cl::NDRange(round_up((count + sites_per_item_ - 1) / sites_per_item_, 4)),
                     cl::NDRange(4));
  }
}

}  // namespace cn3d
