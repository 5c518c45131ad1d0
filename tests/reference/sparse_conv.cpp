#include "tests/reference/sparse_conv.h"

#include <cmath>
#include <stdexcept>
#include <unordered_map>

namespace cn3d::ref {

std::vector<float> sparse_conv(const sparse::SiteSet& in_sites,
                               const std::vector<float>& in_features, int in_stride, int cin,
                               const sparse::SiteSet& out_sites,
                               const sparse::ConvGeometry& geometry, bool submanifold,
                               const std::vector<float>& weight, int cout, const BatchNorm& bn,
                               double leaky_slope) {
  sparse::ConvGeometry g = geometry;
  if (submanifold)
    for (int a = 0; a < 3; ++a) {
      g.stride[a] = 1;
      g.padding[a] = g.kernel[a] / 2;
    }
  const sparse::SparseGrid& ig = in_sites.grid;
  std::unordered_map<int64_t, int> index;
  for (int i = 0; i < in_sites.size(); ++i) {
    const int32_t* c = &in_sites.coords[static_cast<size_t>(i) * 4];
    index[ig.key(c[0], c[1], c[2], c[3])] = i;
  }
  const size_t co_n = static_cast<size_t>(cout);
  std::vector<float> out(static_cast<size_t>(out_sites.size()) * co_n);
  std::vector<double> acc(co_n);
  const int extent[3] = {ig.depth, ig.height, ig.width};
  for (int o = 0; o < out_sites.size(); ++o) {
    const int32_t* c = &out_sites.coords[static_cast<size_t>(o) * 4];
    std::fill(acc.begin(), acc.end(), 0.0);
    int k = 0;
    for (int kd = 0; kd < g.kernel[0]; ++kd)
      for (int kh = 0; kh < g.kernel[1]; ++kh)
        for (int kw = 0; kw < g.kernel[2]; ++kw, ++k) {
          const int off[3] = {kd, kh, kw};
          int in[3];
          bool inside = true;
          for (int a = 0; a < 3; ++a) {
            in[a] = c[a + 1] * g.stride[a] - g.padding[a] + off[a];
            inside = inside && in[a] >= 0 && in[a] < extent[a];
          }
          if (!inside) continue;
          const auto it = index.find(ig.key(c[0], in[0], in[1], in[2]));
          if (it == index.end()) continue;
          const float* x =
              &in_features[static_cast<size_t>(it->second) * static_cast<size_t>(in_stride)];
          for (int ci = 0; ci < cin; ++ci) {
            const double v = x[ci];
            const float* w = &weight[(static_cast<size_t>(k) * static_cast<size_t>(cin) +
                                      static_cast<size_t>(ci)) *
                                     co_n];
            for (size_t co = 0; co < co_n; ++co) acc[co] += v * static_cast<double>(w[co]);
          }
        }
    for (size_t co = 0; co < co_n; ++co) {
      const double y = (acc[co] - bn.running_mean[co]) /
                           std::sqrt(static_cast<double>(bn.running_var[co]) + bn.eps) *
                           bn.weight[co] +
                       bn.bias[co];
      out[static_cast<size_t>(o) * co_n + co] = static_cast<float>(y > 0.0 ? y : leaky_slope * y);
    }
  }
  return out;
}

std::vector<float> sparse_to_bev(const sparse::SiteSet& sites, const std::vector<float>& features,
                                 int stride, int channels) {
  const sparse::SparseGrid& g = sites.grid;
  if (g.batch != 1) throw std::invalid_argument("ref::sparse_to_bev: batch 1 only");
  const size_t plane = static_cast<size_t>(g.height) * static_cast<size_t>(g.width);
  std::vector<float> bev(static_cast<size_t>(channels) * static_cast<size_t>(g.depth) * plane,
                         0.0f);
  for (int i = 0; i < sites.size(); ++i) {
    const int32_t* c = &sites.coords[static_cast<size_t>(i) * 4];
    for (int ch = 0; ch < channels; ++ch)
      bev[static_cast<size_t>(ch * g.depth + c[1]) * plane +
          static_cast<size_t>(c[2]) * static_cast<size_t>(g.width) + static_cast<size_t>(c[3])] =
          features[static_cast<size_t>(i) * static_cast<size_t>(stride) + static_cast<size_t>(ch)];
  }
  return bev;
}

}  // namespace cn3d::ref
