// Rulebooks of the sparse 3D encoder (spec §2), built on the host once per key and frame.
//
// A site is an active voxel (b, z, y, x); its key is the linear index ((b*D + z)*H + y)*W + x.
// The rulebook handed to the kernels is output-stationary: a neighbour table
// [num_out][kernel_volume] of input site indices, -1 where the input is not active, with the
// kernel offset k = kd*kH*kW + kh*kW + kw (x fastest, spec §2). Each output site then sums its
// neighbours in a fixed order, so the device result is deterministic without atomics
// (docs/sparse-encoder.md has the measurements behind this layout).
//
// Both builders are sorted sweeps: with the sites sorted by key, the input key read by output o
// at a fixed (kd, kh) row is a monotone function of o's key, so one pass over the outputs with
// one forward-only cursor per (kd, kh) finds every neighbour (kW consecutive keys per cursor).
// Strided output sites are marked in a bitmap over the output grid and read back in key order,
// so they come out sorted and the same input always gives the same rulebook.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace cn3d::sparse {

// Extent of a sparse tensor's grid (batch, D, H, W).
struct SparseGrid {
  int batch = 1;
  int depth = 0;   // z
  int height = 0;  // y
  int width = 0;   // x
  int64_t cells() const {
    return int64_t{batch} * depth * static_cast<int64_t>(height) * static_cast<int64_t>(width);
  }
  int64_t key(int b, int z, int y, int x) const {
    return ((static_cast<int64_t>(b) * depth + z) * height + y) * static_cast<int64_t>(width) + x;
  }
  bool operator==(const SparseGrid&) const = default;
};

// Kernel, stride and padding per axis (d, h, w).
struct ConvGeometry {
  std::array<int, 3> kernel{3, 3, 3};
  std::array<int, 3> stride{1, 1, 1};
  std::array<int, 3> padding{1, 1, 1};
  int volume() const { return kernel[0] * kernel[1] * kernel[2]; }
  // out = (in + 2p - k) / s + 1 per axis (spec §2); throws std::invalid_argument when an axis
  // would have no output or the geometry is invalid.
  SparseGrid output_grid(const SparseGrid& in) const;
  // Outputs one input can feed along an axis at most: ceil(k / s). Their product bounds the
  // strided output count by that many times the input count.
  int max_fanout() const;
};

// Active sites of one stage: coords [size][4] (b, z, y, x).
struct SiteSet {
  SparseGrid grid;
  std::vector<int32_t> coords;
  int size() const { return static_cast<int>(coords.size() / 4); }
};

// The keys of a SiteSet in increasing order, with the site index of each (empty `index`: the
// sites are already sorted, index i is site i).
struct SortedSites {
  std::vector<int64_t> keys;
  std::vector<int32_t> index;
  int site(size_t i) const { return index.empty() ? static_cast<int>(i) : index[i]; }
};

struct Rulebook {
  ConvGeometry geometry;
  bool submanifold = false;
  int num_in = 0;
  int num_out = 0;
  // [num_out][geometry.volume()] input site index or -1.
  std::vector<int32_t> neighbors;
  // Pairs (non-negative neighbour entries): the real work of the conv is 2 * pairs * Cin * Cout.
  size_t pairs = 0;
};

// Rulebook construction; its large scratch (radix buffers, the output bitmap) is kept between
// frames.
class RulebookBuilder {
 public:
  // Sorts the sites by key (radix sort). Duplicate sites or coordinates outside the grid:
  // std::invalid_argument.
  void sort(const SiteSet& sites, SortedSites& out);

  // Submanifold conv (stride 1; padding kernel/2 whatever the layer says, spec §2): output
  // sites = input sites, in input order. Odd kernel sizes only. `sorted` must be sort(sites)
  // (or empty index if `sites` is sorted by key).
  void submanifold(const SiteSet& sites, const SortedSites& sorted, const ConvGeometry& geometry,
                   Rulebook& out);

  // Strided sparse conv: output sites = every output-grid site whose receptive field holds an
  // active input, sorted by key, written to out_sites (its grid = geometry.output_grid).
  // Output o reads input o*s - p + k per axis. Any input order.
  void strided(const SiteSet& sites, const ConvGeometry& geometry, Rulebook& out,
               SiteSet& out_sites);

 private:
  std::vector<uint64_t> radix_a_;
  std::vector<uint64_t> radix_b_;
  std::vector<uint64_t> bitmap_;  // one bit per output-grid cell, all-zero between calls
  std::vector<uint32_t> rank_;    // marked cells before each bitmap word
  std::array<std::vector<int>, 3> axis_lo_, axis_hi_;  // outputs fed per input coordinate
  std::vector<int64_t> out_keys_;
};

}  // namespace cn3d::sparse
