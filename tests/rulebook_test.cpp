// Rulebooks (host/sparse/rulebook) against brute-force enumeration: every output site of the
// grid, every kernel offset, a std::map lookup of the input it reads.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>

#include "host/sparse/rulebook.h"

namespace cn3d::sparse {
namespace {

struct Expected {
  std::vector<int32_t> out_coords;  // [n][4]
  std::vector<int32_t> neighbors;   // [n][volume]
};

std::map<int64_t, int> site_map(const SiteSet& sites) {
  std::map<int64_t, int> map;
  for (int i = 0; i < sites.size(); ++i) {
    const int32_t* c = &sites.coords[static_cast<size_t>(i) * 4];
    map[sites.grid.key(c[0], c[1], c[2], c[3])] = i;
  }
  return map;
}

// Input read by output coordinate o at offset (kd, kh, kw), or -1.
int lookup(const std::map<int64_t, int>& map, const SparseGrid& g, int b, const int o[3],
           const ConvGeometry& geo, int kd, int kh, int kw) {
  const int k[3] = {kd, kh, kw};
  int in[3];
  const int extent[3] = {g.depth, g.height, g.width};
  for (int a = 0; a < 3; ++a) {
    in[a] = o[a] * geo.stride[a] - geo.padding[a] + k[a];
    if (in[a] < 0 || in[a] >= extent[a]) return -1;
  }
  const auto it = map.find(g.key(b, in[0], in[1], in[2]));
  return it == map.end() ? -1 : it->second;
}

Expected brute_submanifold(const SiteSet& sites, int kernel) {
  const ConvGeometry geo{{kernel, kernel, kernel}, {1, 1, 1}, {kernel / 2, kernel / 2, kernel / 2}};
  const auto map = site_map(sites);
  Expected e;
  e.out_coords = sites.coords;
  for (int i = 0; i < sites.size(); ++i) {
    const int32_t* c = &sites.coords[static_cast<size_t>(i) * 4];
    const int o[3] = {c[1], c[2], c[3]};
    for (int kd = 0; kd < kernel; ++kd)
      for (int kh = 0; kh < kernel; ++kh)
        for (int kw = 0; kw < kernel; ++kw)
          e.neighbors.push_back(lookup(map, sites.grid, c[0], o, geo, kd, kh, kw));
  }
  return e;
}

Expected brute_strided(const SiteSet& sites, const ConvGeometry& geo) {
  const SparseGrid og = geo.output_grid(sites.grid);
  const auto map = site_map(sites);
  Expected e;
  for (int b = 0; b < og.batch; ++b)
    for (int z = 0; z < og.depth; ++z)
      for (int y = 0; y < og.height; ++y)
        for (int x = 0; x < og.width; ++x) {
          const int o[3] = {z, y, x};
          std::vector<int32_t> row;
          bool any = false;
          for (int kd = 0; kd < geo.kernel[0]; ++kd)
            for (int kh = 0; kh < geo.kernel[1]; ++kh)
              for (int kw = 0; kw < geo.kernel[2]; ++kw) {
                row.push_back(lookup(map, sites.grid, b, o, geo, kd, kh, kw));
                any = any || row.back() >= 0;
              }
          if (!any) continue;
          e.out_coords.insert(e.out_coords.end(), {b, z, y, x});
          e.neighbors.insert(e.neighbors.end(), row.begin(), row.end());
        }
  return e;
}

size_t count_pairs(const std::vector<int32_t>& table) {
  return static_cast<size_t>(
      std::count_if(table.begin(), table.end(), [](int v) { return v >= 0; }));
}

// Random distinct sites with a share forced onto the grid faces, in random order.
SiteSet random_sites(const SparseGrid& grid, double density, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  SiteSet s;
  s.grid = grid;
  for (int b = 0; b < grid.batch; ++b)
    for (int z = 0; z < grid.depth; ++z)
      for (int y = 0; y < grid.height; ++y)
        for (int x = 0; x < grid.width; ++x) {
          const bool border = z == 0 || y == 0 || x == 0 || z == grid.depth - 1 ||
                              y == grid.height - 1 || x == grid.width - 1;
          if (unit(rng) < (border ? 2.0 * density : density))
            s.coords.insert(s.coords.end(), {b, z, y, x});
        }
  // Shuffle site order (the voxelizer's order is not sorted).
  const size_t n = static_cast<size_t>(s.size());
  for (size_t i = n; i > 1; --i) {
    const size_t j = std::uniform_int_distribution<size_t>(0, i - 1)(rng);
    std::swap_ranges(s.coords.begin() + static_cast<long>(4 * (i - 1)),
                     s.coords.begin() + static_cast<long>(4 * i),
                     s.coords.begin() + static_cast<long>(4 * j));
  }
  return s;
}

void check_submanifold(const SiteSet& sites, int kernel) {
  RulebookBuilder builder;
  SortedSites sorted;
  builder.sort(sites, sorted);
  Rulebook rb;
  builder.submanifold(sites, sorted, ConvGeometry{{kernel, kernel, kernel}, {1, 1, 1}, {0, 0, 0}},
                      rb);
  const Expected e = brute_submanifold(sites, kernel);
  EXPECT_TRUE(rb.submanifold);
  EXPECT_EQ(rb.num_out, sites.size());
  EXPECT_EQ(rb.neighbors, e.neighbors);
  EXPECT_EQ(rb.pairs, count_pairs(e.neighbors));
  // The centre offset is the identity and the table is symmetric: i reads j at k iff j reads
  // i at the mirrored offset.
  const int volume = kernel * kernel * kernel;
  for (int i = 0; i < rb.num_out; ++i) {
    EXPECT_EQ(rb.neighbors[static_cast<size_t>(i * volume + volume / 2)], i);
    for (int k = 0; k < volume; ++k) {
      const int j = rb.neighbors[static_cast<size_t>(i * volume + k)];
      if (j >= 0) {
        EXPECT_EQ(rb.neighbors[static_cast<size_t>(j * volume + volume - 1 - k)], i);
      }
    }
  }
}

void check_strided(const SiteSet& sites, const ConvGeometry& geo) {
  RulebookBuilder builder;
  Rulebook rb;
  SiteSet out;
  builder.strided(sites, geo, rb, out);
  const Expected e = brute_strided(sites, geo);
  EXPECT_FALSE(rb.submanifold);
  EXPECT_EQ(out.grid, geo.output_grid(sites.grid));
  EXPECT_EQ(out.coords, e.out_coords);
  EXPECT_EQ(rb.neighbors, e.neighbors);
  EXPECT_EQ(rb.pairs, count_pairs(e.neighbors));
  EXPECT_LE(rb.num_out, sites.size() * geo.max_fanout());
  // Reusing the builder (warm scratch) on the same input gives the same rulebook.
  Rulebook again;
  SiteSet out_again;
  builder.strided(sites, geo, again, out_again);
  EXPECT_EQ(again.neighbors, rb.neighbors);
  EXPECT_EQ(out_again.coords, out.coords);
}

const ConvGeometry kDown{{3, 3, 3}, {2, 2, 2}, {1, 1, 1}};
const ConvGeometry kLast{{3, 1, 1}, {2, 1, 1}, {0, 0, 0}};

TEST(Rulebook, SubmanifoldRandomGridsMatchBruteForce) {
  const SparseGrid grids[] = {{1, 5, 7, 9}, {2, 4, 6, 11}, {1, 1, 1, 13}, {1, 3, 17, 2}};
  unsigned seed = 1;
  for (const auto& grid : grids)
    for (double density : {0.05, 0.3, 0.9}) {
      SCOPED_TRACE("grid " + std::to_string(grid.depth) + "x" + std::to_string(grid.height) + "x" +
                   std::to_string(grid.width) + " density " + std::to_string(density));
      const SiteSet sites = random_sites(grid, density, seed++);
      check_submanifold(sites, 3);
      check_submanifold(sites, 1);
      check_submanifold(sites, 5);
    }
}

TEST(Rulebook, StridedRandomGridsMatchBruteForce) {
  const SparseGrid grids[] = {{1, 5, 7, 9}, {2, 6, 5, 8}, {1, 3, 3, 3}, {1, 7, 1, 10}};
  const ConvGeometry geometries[] = {
      kDown,
      kLast,
      {{2, 2, 2}, {2, 2, 2}, {0, 0, 0}},
      {{3, 3, 3}, {3, 2, 1}, {0, 1, 1}},
      {{3, 3, 3}, {2, 2, 2}, {2, 2, 2}},  // padding > kernel/2: window starts can step back
      {{1, 3, 2}, {1, 1, 2}, {0, 1, 1}},
  };
  unsigned seed = 100;
  for (const auto& grid : grids)
    for (const auto& geo : geometries)
      for (double density : {0.04, 0.4}) {
        SCOPED_TRACE("grid " + std::to_string(grid.depth) + "x" + std::to_string(grid.height) +
                     "x" + std::to_string(grid.width) + " kernel " + std::to_string(geo.kernel[0]) +
                     std::to_string(geo.kernel[1]) + std::to_string(geo.kernel[2]) + " stride " +
                     std::to_string(geo.stride[0]) + std::to_string(geo.stride[1]) +
                     std::to_string(geo.stride[2]) + " density " + std::to_string(density));
        if (geo.kernel[1] > grid.height + 2 * geo.padding[1]) continue;
        check_strided(random_sites(grid, density, seed++), geo);
      }
}

TEST(Rulebook, SingleSiteOnEveryCorner) {
  const SparseGrid grid{1, 4, 5, 6};
  for (int z : {0, 3})
    for (int y : {0, 4})
      for (int x : {0, 5}) {
        SiteSet sites{grid, {0, z, y, x}};
        check_submanifold(sites, 3);
        check_strided(sites, kDown);
        check_strided(sites, kLast);
      }
}

TEST(Rulebook, EmptyInputGivesEmptyRulebooks) {
  const SiteSet sites{{1, 4, 5, 6}, {}};
  RulebookBuilder builder;
  SortedSites sorted;
  builder.sort(sites, sorted);
  Rulebook rb;
  builder.submanifold(sites, sorted, kDown, rb);
  EXPECT_EQ(rb.num_out, 0);
  EXPECT_TRUE(rb.neighbors.empty());
  SiteSet out;
  builder.strided(sites, kDown, rb, out);
  EXPECT_EQ(rb.num_out, 0);
  EXPECT_EQ(out.size(), 0);
  EXPECT_EQ(rb.pairs, 0u);
}

TEST(Rulebook, OutputShapesFollowTheSpec) {
  // KITTI stages of spec §2.
  SparseGrid g{1, 40, 1600, 1408};
  g = kDown.output_grid(g);
  EXPECT_EQ(g, (SparseGrid{1, 20, 800, 704}));
  g = kDown.output_grid(kDown.output_grid(g));
  EXPECT_EQ(g, (SparseGrid{1, 5, 200, 176}));
  EXPECT_EQ(kLast.output_grid(g), (SparseGrid{1, 2, 200, 176}));
  EXPECT_EQ(kDown.max_fanout(), 8);
  EXPECT_EQ(kLast.max_fanout(), 2);
  EXPECT_THROW(ConvGeometry({{5, 1, 1}, {1, 1, 1}, {0, 0, 0}}).output_grid({1, 3, 3, 3}),
               std::invalid_argument);
}

TEST(Rulebook, RejectsDuplicatesAndOutOfGridSites) {
  RulebookBuilder builder;
  SortedSites sorted;
  EXPECT_THROW(builder.sort(SiteSet{{1, 2, 2, 2}, {0, 1, 1, 1, 0, 1, 1, 1}}, sorted),
               std::invalid_argument);
  EXPECT_THROW(builder.sort(SiteSet{{1, 2, 2, 2}, {0, 2, 1, 1}}, sorted), std::invalid_argument);
}

}  // namespace
}  // namespace cn3d::sparse
