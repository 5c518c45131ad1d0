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

// Submanifold neighbour table in one pass over the sites in key order. For each (kd, kh) row
// before the centre row, a cursor into the sorted keys moves forward to the row's window start
// key + ((kd - pd) * H + (kh - ph)) * W - pw, which is monotone in the key; the kW keys after it
// are the candidates. The table is symmetric (o reads i at k iff i reads o at K-1-k), so each
// hit is written twice and the rows after the centre are never searched; in the centre row the
// x-neighbours are the following sorted keys and the centre itself is the identity.
//
// KD/KH/KW > 0 fix the kernel size at compile time (the encoder's 3x3x3, fully unrolled); 0
// reads it from the geometry.
template <int KD, int KH, int KW>
void fill_table(const SiteSet& sites, const SortedSites& sorted, const ConvGeometry& g,
                Rulebook& rb) {
  const int kd_n = KD > 0 ? KD : g.kernel[0];
  const int kh_n = KH > 0 ? KH : g.kernel[1];
  const int kw_n = KW > 0 ? KW : g.kernel[2];
  const int volume = kd_n * kh_n * kw_n;
  const int64_t depth = sites.grid.depth, height = sites.grid.height, width = sites.grid.width;
  const int64_t pd = kd_n / 2, ph = kh_n / 2, pw = kw_n / 2;
  const int64_t n = sites.size();
  rb.neighbors.assign(static_cast<size_t>(n) * static_cast<size_t>(volume), -1);
  int32_t* const table = rb.neighbors.data();
  const int64_t* const keys = sorted.keys.data();
  const int32_t* const index = sorted.index.empty() ? nullptr : sorted.index.data();
  const int32_t* const coords = sites.coords.data();
  const int centre_row = (kd_n / 2) * kh_n + kh_n / 2;
  constexpr int kMaxRows = 64;
  if (centre_row > kMaxRows) throw std::invalid_argument("rulebook: kernel has too many rows");
  int64_t cursor[kMaxRows] = {};
  size_t pairs = 0;
  for (int64_t p = 0; p < n; ++p) {
    const int32_t o = index ? index[p] : static_cast<int32_t>(p);
    const int32_t* c = coords + static_cast<size_t>(o) * 4;
    int32_t* row_out = table + static_cast<size_t>(o) * static_cast<size_t>(volume);
    const int64_t key = keys[p];
    // Centre row: identity, then x + dx at the following sorted keys (mirrored to x - dx).
    const int centre = volume / 2;
    row_out[centre] = o;
    ++pairs;
    for (int64_t q = p + 1; q < n && keys[q] - key <= pw; ++q) {
      const int64_t dx = keys[q] - key;
      if (c[3] + dx >= width) break;  // wrapped into the next row
      const int32_t i = index ? index[q] : static_cast<int32_t>(q);
      row_out[centre + dx] = i;
      table[static_cast<size_t>(i) * static_cast<size_t>(volume) +
            static_cast<size_t>(centre - dx)] = o;
      pairs += 2;
    }
    for (int r = 0; r < centre_row; ++r) {
      const int64_t dz = r / kh_n - pd, dy = r % kh_n - ph;
      if (c[1] + dz < 0 || c[1] + dz >= depth || c[2] + dy < 0 || c[2] + dy >= height) continue;
      const int64_t base = key + (dz * height + dy) * width - pw;
      int64_t j = cursor[r];
      while (j < n && keys[j] < base) ++j;
      cursor[r] = j;
      for (int64_t q = j; q < n; ++q) {
        const int64_t w = keys[q] - base;
        if (w >= kw_n) break;
        const int64_t ix = c[3] - pw + w;
        if (ix < 0 || ix >= width) continue;  // the key wrapped into the next/previous row
        const int32_t i = index ? index[q] : static_cast<int32_t>(q);
        const int k = r * kw_n + static_cast<int>(w);
        row_out[k] = i;
        table[static_cast<size_t>(i) * static_cast<size_t>(volume) +
              static_cast<size_t>(volume - 1 - k)] = o;
        pairs += 2;
      }
    }
  }
  rb.pairs = pairs;
  rb.num_in = static_cast<int>(n);
  rb.num_out = static_cast<int>(n);
  rb.geometry = g;
}

void fill_submanifold(const SiteSet& sites, const SortedSites& sorted, const ConvGeometry& g,
                      Rulebook& rb) {
  if (g.kernel == std::array<int, 3>{3, 3, 3})
    fill_table<3, 3, 3>(sites, sorted, g, rb);
  else
    fill_table<0, 0, 0>(sites, sorted, g, rb);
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
  fill_submanifold(sites, sorted, g, out);
  out.submanifold = true;
}

void RulebookBuilder::strided(const SiteSet& sites, const ConvGeometry& geometry, Rulebook& out,
                              SiteSet& out_sites) {
  const SparseGrid og = geometry.output_grid(sites.grid);
  const int64_t cells = og.cells();
  const size_t words = static_cast<size_t>((cells + 63) / 64);
  if (bitmap_.size() < words) bitmap_.resize(words, 0);  // kept all-zero between calls
  if (rank_.size() < words) rank_.resize(words);
  const size_t n_in = static_cast<size_t>(sites.size());
  for (size_t i = 0; i < n_in; ++i) check_site(sites.grid, &sites.coords[i * 4]);

  // The outputs one input feeds along an axis: o*s - p <= c <= o*s - p + k - 1, o in the grid.
  // Tabulated per input coordinate once per call, so the loops below divide nothing.
  const int in_extent[3] = {sites.grid.depth, sites.grid.height, sites.grid.width};
  const int out_extent[3] = {og.depth, og.height, og.width};
  for (int a = 0; a < 3; ++a) {
    const int64_t st = geometry.stride[a], p = geometry.padding[a], k = geometry.kernel[a];
    axis_lo_[a].resize(static_cast<size_t>(in_extent[a]));
    axis_hi_[a].resize(static_cast<size_t>(in_extent[a]));
    for (int64_t c = 0; c < in_extent[a]; ++c) {
      axis_lo_[a][static_cast<size_t>(c)] =
          static_cast<int>(std::max<int64_t>(0, -floor_div(-(c + p - k + 1), st)));
      axis_hi_[a][static_cast<size_t>(c)] =
          static_cast<int>(std::min<int64_t>(out_extent[a] - 1, floor_div(c + p, st)));
    }
  }
  const auto axis_range = [&](const int32_t* c, int a, int& lo, int& hi) {
    lo = axis_lo_[a][static_cast<size_t>(c[a + 1])];
    hi = axis_hi_[a][static_cast<size_t>(c[a + 1])];
  };

  // 1. Mark every output whose receptive field holds an input.
  for (size_t i = 0; i < n_in; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) axis_range(c, a, lo[a], hi[a]);
    for (int z = lo[0]; z <= hi[0]; ++z)
      for (int y = lo[1]; y <= hi[1]; ++y)
        for (int x = lo[2]; x <= hi[2]; ++x) {
          const auto key = static_cast<uint64_t>(og.key(c[0], z, y, x));
          bitmap_[key >> 6] |= uint64_t{1} << (key & 63);
        }
  }
  // 2. Read the marks back in key order: the output sites, sorted, and the rank of each word
  //    (outputs before it), so any marked key's output index is one popcount away.
  out_keys_.clear();
  uint32_t count = 0;
  for (size_t w = 0; w < words; ++w) {
    uint64_t bits = bitmap_[w];
    rank_[w] = count;
    if (bits == 0) continue;
    count += static_cast<uint32_t>(std::popcount(bits));
    while (bits != 0) {
      out_keys_.push_back(
          static_cast<int64_t>(w * 64 + static_cast<size_t>(std::countr_zero(bits))));
      bits &= bits - 1;
    }
  }
  const size_t n_out = out_keys_.size();
  out_sites.grid = og;
  out_sites.coords.resize(n_out * 4);
  // Coordinates of the sorted keys by walking the rows forward (no division per site).
  {
    int32_t b = 0, z = 0, y = 0;
    int64_t row_start = 0;
    for (size_t i = 0; i < n_out; ++i) {
      const int64_t key = out_keys_[i];
      while (key >= row_start + og.width) {
        row_start += og.width;
        if (++y == og.height) {
          y = 0;
          if (++z == og.depth) {
            z = 0;
            ++b;
          }
        }
      }
      int32_t* c = &out_sites.coords[i * 4];
      c[0] = b;
      c[1] = z;
      c[2] = y;
      c[3] = static_cast<int32_t>(key - row_start);
    }
  }
  // 3. Input-major fill: input i at offset k of output o gives table[rank(o)][k] = i. For a
  //    given output and offset the input is unique, so every entry is written at most once.
  const int kh_n = geometry.kernel[1], kw_n = geometry.kernel[2];
  const int kvol = geometry.volume();
  out.neighbors.assign(n_out * static_cast<size_t>(kvol), -1);
  int32_t* const table = out.neighbors.data();
  size_t pairs = 0;
  for (size_t i = 0; i < n_in; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) axis_range(c, a, lo[a], hi[a]);
    for (int z = lo[0]; z <= hi[0]; ++z) {
      const int kd = c[1] - (z * geometry.stride[0] - geometry.padding[0]);
      for (int y = lo[1]; y <= hi[1]; ++y) {
        const int kh = c[2] - (y * geometry.stride[1] - geometry.padding[1]);
        for (int x = lo[2]; x <= hi[2]; ++x) {
          const int kw = c[3] - (x * geometry.stride[2] - geometry.padding[2]);
          const auto key = static_cast<uint64_t>(og.key(c[0], z, y, x));
          const uint64_t below = bitmap_[key >> 6] & ((uint64_t{1} << (key & 63)) - 1);
          const size_t o = rank_[key >> 6] + static_cast<size_t>(std::popcount(below));
          table[o * static_cast<size_t>(kvol) + static_cast<size_t>((kd * kh_n + kh) * kw_n + kw)] =
              static_cast<int32_t>(i);
          ++pairs;
        }
      }
    }
  }
  // Leave the bitmap all-zero for the next call.
  for (const int64_t key : out_keys_) bitmap_[static_cast<size_t>(key) >> 6] = 0;
  out.pairs = pairs;
  out.num_in = sites.size();
  out.num_out = static_cast<int>(n_out);
  out.geometry = geometry;
  out.submanifold = false;
}

}  // namespace cn3d::sparse
