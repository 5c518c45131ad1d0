#include "host/sparse/rulebook.h"

#include <algorithm>
#include <bit>
#include <stdexcept>
#include <string>

namespace cn3d::sparse {
namespace {

constexpr int kIndexBits = 24;  // site index in the low bits of the packed radix key
constexpr int kRadixBits = 11;

int64_t floor_div(int64_t a, int64_t b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

std::string grid_text(const SparseGrid& g) {
  return std::to_string(g.batch) + "x" + std::to_string(g.depth) + "x" + std::to_string(g.height) +
         "x" + std::to_string(g.width);
}

void check_site(const SparseGrid& grid, const int32_t* c) {
  if (c[0] < 0 || c[0] >= grid.batch || c[1] < 0 || c[1] >= grid.depth || c[2] < 0 ||
      c[2] >= grid.height || c[3] < 0 || c[3] >= grid.width)
    throw std::invalid_argument("sparse site (" + std::to_string(c[0]) + ", " +
                                std::to_string(c[1]) + ", " + std::to_string(c[2]) + ", " +
                                std::to_string(c[3]) + ") outside the grid " + grid_text(grid));
}

// One pass over the output sites in key order. For each (kd, kh) row a cursor into the sorted
// input keys moves forward to the first key >= the row's window start; the kW keys after it
// are the candidates. The window start is monotone in the output key for every geometry of
// the encoder; a step backwards (possible only for exotic paddings) falls back to a binary
// search, so the result is exact in every case.
void fill_table(const SiteSet& in, const SortedSites& in_sorted, const SiteSet& out,
                const SortedSites& out_sorted, const ConvGeometry& g, Rulebook& rb) {
  const int volume = g.volume();
  const int kd_n = g.kernel[0], kh_n = g.kernel[1], kw_n = g.kernel[2];
  const SparseGrid& ig = in.grid;
  const int64_t n_out = out.size();
  rb.neighbors.assign(static_cast<size_t>(n_out) * static_cast<size_t>(volume), -1);
  const std::vector<int64_t>& keys = in_sorted.keys;
  const int64_t n_in = static_cast<int64_t>(keys.size());
  std::vector<int64_t> cursor(static_cast<size_t>(kd_n * kh_n), 0);
  std::vector<int64_t> last(static_cast<size_t>(kd_n * kh_n), INT64_MIN);
  size_t pairs = 0;
  for (int64_t p = 0; p < n_out; ++p) {
    const int o = out_sorted.site(static_cast<size_t>(p));
    const int32_t* c = &out.coords[static_cast<size_t>(o) * 4];
    int32_t* row_out = &rb.neighbors[static_cast<size_t>(o) * static_cast<size_t>(volume)];
    const int64_t ix0 = int64_t{c[3]} * g.stride[2] - g.padding[2];
    for (int kd = 0; kd < kd_n; ++kd) {
      const int64_t iz = int64_t{c[1]} * g.stride[0] - g.padding[0] + kd;
      if (iz < 0 || iz >= ig.depth) continue;
      for (int kh = 0; kh < kh_n; ++kh) {
        const int64_t iy = int64_t{c[2]} * g.stride[1] - g.padding[1] + kh;
        if (iy < 0 || iy >= ig.height) continue;
        const int r = kd * kh_n + kh;
        const int64_t base = ((int64_t{c[0]} * ig.depth + iz) * ig.height + iy) * ig.width + ix0;
        int64_t j = cursor[static_cast<size_t>(r)];
        if (base < last[static_cast<size_t>(r)]) {
          j = std::lower_bound(keys.begin(), keys.end(), base) - keys.begin();
        } else {
          while (j < n_in && keys[static_cast<size_t>(j)] < base) ++j;
        }
        cursor[static_cast<size_t>(r)] = j;
        last[static_cast<size_t>(r)] = base;
        for (int64_t q = j; q < n_in; ++q) {
          const int64_t w = keys[static_cast<size_t>(q)] - base;
          if (w >= kw_n) break;
          const int64_t ix = ix0 + w;
          if (ix < 0 || ix >= ig.width) continue;  // the key wrapped into the next/previous row
          row_out[r * kw_n + w] = in_sorted.site(static_cast<size_t>(q));
          ++pairs;
        }
      }
    }
  }
  rb.pairs = pairs;
  rb.num_in = in.size();
  rb.num_out = static_cast<int>(n_out);
  rb.geometry = g;
}

}  // namespace

SparseGrid ConvGeometry::output_grid(const SparseGrid& in) const {
  const int extent[3] = {in.depth, in.height, in.width};
  int out[3];
  for (int a = 0; a < 3; ++a) {
    if (kernel[a] < 1 || stride[a] < 1 || padding[a] < 0)
      throw std::invalid_argument("ConvGeometry: kernel and stride must be >= 1, padding >= 0");
    const int span = extent[a] + 2 * padding[a] - kernel[a];
    if (span < 0)
      throw std::invalid_argument("ConvGeometry: kernel larger than the padded input on axis " +
                                  std::to_string(a) + " of grid " + grid_text(in));
    out[a] = span / stride[a] + 1;
  }
  return SparseGrid{in.batch, out[0], out[1], out[2]};
}

int ConvGeometry::max_fanout() const {
  int n = 1;
  for (int a = 0; a < 3; ++a) n *= (kernel[a] + stride[a] - 1) / stride[a];
  return n;
}

void RulebookBuilder::sort(const SiteSet& sites, SortedSites& out) {
  const size_t n = static_cast<size_t>(sites.size());
  const int64_t cells = sites.grid.cells();
  if (n >= (size_t{1} << kIndexBits))
    throw std::invalid_argument("RulebookBuilder::sort: more than 2^24 sites");
  if (cells > (int64_t{1} << (64 - kIndexBits)))
    throw std::invalid_argument("RulebookBuilder::sort: grid of more than 2^40 cells");
  radix_a_.resize(n);
  radix_b_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    check_site(sites.grid, c);
    const auto key = static_cast<uint64_t>(sites.grid.key(c[0], c[1], c[2], c[3]));
    radix_a_[i] = (key << kIndexBits) | i;
  }
  // LSD radix sort on the key bits only (the index bits are already in order).
  const int key_bits =
      cells <= 1 ? 1 : static_cast<int>(std::bit_width(static_cast<uint64_t>(cells - 1)));
  std::vector<uint32_t> count(size_t{1} << kRadixBits);
  for (int shift = kIndexBits; shift < kIndexBits + key_bits; shift += kRadixBits) {
    std::fill(count.begin(), count.end(), 0u);
    const uint64_t mask = (uint64_t{1} << kRadixBits) - 1;
    for (size_t i = 0; i < n; ++i) ++count[(radix_a_[i] >> shift) & mask];
    uint32_t sum = 0;
    for (auto& c : count) {
      const uint32_t v = c;
      c = sum;
      sum += v;
    }
    for (size_t i = 0; i < n; ++i) radix_b_[count[(radix_a_[i] >> shift) & mask]++] = radix_a_[i];
    radix_a_.swap(radix_b_);
  }
  out.keys.resize(n);
  out.index.resize(n);
  const uint64_t index_mask = (uint64_t{1} << kIndexBits) - 1;
  for (size_t i = 0; i < n; ++i) {
    out.keys[i] = static_cast<int64_t>(radix_a_[i] >> kIndexBits);
    out.index[i] = static_cast<int32_t>(radix_a_[i] & index_mask);
    if (i > 0 && out.keys[i] == out.keys[i - 1])
      throw std::invalid_argument("RulebookBuilder::sort: duplicate site key " +
                                  std::to_string(out.keys[i]));
  }
}

void RulebookBuilder::submanifold(const SiteSet& sites, const SortedSites& sorted,
                                  const ConvGeometry& geometry, Rulebook& out) {
  ConvGeometry g = geometry;
  for (int a = 0; a < 3; ++a) {
    if (g.kernel[a] % 2 == 0)
      throw std::invalid_argument("submanifold rulebook: kernel sizes must be odd");
    g.stride[a] = 1;
    g.padding[a] = g.kernel[a] / 2;
  }
  if (sorted.keys.size() != static_cast<size_t>(sites.size()))
    throw std::invalid_argument("submanifold rulebook: sorted view does not match the sites");
  fill_table(sites, sorted, sites, sorted, g, out);
  out.submanifold = true;
}

void RulebookBuilder::strided(const SiteSet& sites, const SortedSites& sorted,
                              const ConvGeometry& geometry, Rulebook& out, SiteSet& out_sites) {
  if (sorted.keys.size() != static_cast<size_t>(sites.size()))
    throw std::invalid_argument("strided rulebook: sorted view does not match the sites");
  const SparseGrid og = geometry.output_grid(sites.grid);
  const int64_t cells = og.cells();
  const size_t words = static_cast<size_t>((cells + 63) / 64);
  if (bitmap_.size() < words) bitmap_.resize(words, 0);  // kept all-zero between calls
  // Mark every output whose receptive field holds an input: along an axis, input i feeds the
  // outputs o with o*s - p <= i <= o*s - p + k - 1.
  const int out_extent[3] = {og.depth, og.height, og.width};
  const size_t n_in = static_cast<size_t>(sites.size());
  for (size_t i = 0; i < n_in; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      const int64_t s = geometry.stride[a], p = geometry.padding[a], k = geometry.kernel[a];
      lo[a] =
          static_cast<int>(std::max<int64_t>(0, -floor_div(-(int64_t{c[a + 1]} + p - k + 1), s)));
      hi[a] = static_cast<int>(
          std::min<int64_t>(out_extent[a] - 1, floor_div(int64_t{c[a + 1]} + p, s)));
    }
    for (int z = lo[0]; z <= hi[0]; ++z)
      for (int y = lo[1]; y <= hi[1]; ++y)
        for (int x = lo[2]; x <= hi[2]; ++x) {
          const auto key = static_cast<uint64_t>(og.key(c[0], z, y, x));
          bitmap_[key >> 6] |= uint64_t{1} << (key & 63);
        }
  }
  // Read the marks back in key order, clearing the bitmap as we go.
  out_keys_.clear();
  for (size_t w = 0; w < words; ++w) {
    uint64_t bits = bitmap_[w];
    if (bits == 0) continue;
    bitmap_[w] = 0;
    while (bits != 0) {
      out_keys_.push_back(
          static_cast<int64_t>(w * 64 + static_cast<size_t>(std::countr_zero(bits))));
      bits &= bits - 1;
    }
  }
  const size_t n_out = out_keys_.size();
  out_sites.grid = og;
  out_sites.coords.resize(n_out * 4);
  const int64_t plane = int64_t{og.height} * og.width;
  const int64_t volume = plane * og.depth;
  for (size_t i = 0; i < n_out; ++i) {
    const int64_t key = out_keys_[i];
    int32_t* c = &out_sites.coords[i * 4];
    c[0] = static_cast<int32_t>(key / volume);
    const int64_t rest = key - int64_t{c[0]} * volume;
    c[1] = static_cast<int32_t>(rest / plane);
    const int64_t in_plane = rest - int64_t{c[1]} * plane;
    c[2] = static_cast<int32_t>(in_plane / og.width);
    c[3] = static_cast<int32_t>(in_plane - int64_t{c[2]} * og.width);
  }
  SortedSites out_sorted;
  out_sorted.keys.swap(out_keys_);  // index empty: already sorted
  fill_table(sites, sorted, out_sites, out_sorted, geometry, out);
  out_keys_.swap(out_sorted.keys);
  out.submanifold = false;
}

}  // namespace cn3d::sparse
