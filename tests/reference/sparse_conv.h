// Plain reference of one sparse conv layer (spec §2): per output site, a loop over the kernel
// offsets that looks the input up by its coordinates (no rulebook), accumulates in double, then
// BatchNorm (eps from the BatchNorm) and LeakyReLU (slope 0.01 unless given).
#pragma once

#include <vector>

#include "host/ops/batch_norm.h"
#include "host/sparse/rulebook.h"

namespace cn3d::ref {

// in_features: [in_sites.size()][in_stride] (channels 0..cin-1 used); weight [K][cin][cout]
// (the checkpoint's [kD][kH][kW][Cin][Cout]); returns [out_sites.size()][cout]. Submanifold:
// out_sites must be in_sites and the padding is kernel/2, stride 1.
std::vector<float> sparse_conv(const sparse::SiteSet& in_sites,
                               const std::vector<float>& in_features, int in_stride, int cin,
                               const sparse::SiteSet& out_sites,
                               const sparse::ConvGeometry& geometry, bool submanifold,
                               const std::vector<float>& weight, int cout, const BatchNorm& bn,
                               double leaky_slope = 0.01);

// The BEV map of spec §2 in planar [cout * D][H][W]: channel c*D + d, zero where no site.
std::vector<float> sparse_to_bev(const sparse::SiteSet& sites, const std::vector<float>& features,
                                 int stride, int channels);

}  // namespace cn3d::ref
