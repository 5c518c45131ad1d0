// The device sparse conv (host/ops/sparse_conv + kernels/sparse_conv.cl) against the plain
// reference (tests/reference/sparse_conv) on random sparse tensors with odd channel counts.
#include <gtest/gtest.h>

#include <random>

#include "host/ops/sparse_conv.h"
#include "host/sparse/rulebook.h"
#include "tests/reference/sparse_conv.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"

namespace cn3d {
namespace {

// Inputs U(-1, 1), weights U(-1, 1) / sqrt(K * Cin): outputs are O(1). The device sums up to
// 27 * 64 float products with FMA where the reference sums in double; BN and its rounding add
// a few ulp.
constexpr test::Tolerance kConvTolerance{2e-5, 1e-4};

BatchNorm random_bn(int channels, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  BatchNorm bn;
  for (int c = 0; c < channels; ++c) {
    bn.weight.push_back(0.5f + u(rng));
    bn.bias.push_back(u(rng) - 0.5f);
    bn.running_mean.push_back(0.2f * (u(rng) - 0.5f));
    bn.running_var.push_back(0.5f + u(rng));
  }
  return bn;
}

sparse::SiteSet random_sites(const sparse::SparseGrid& grid, double density, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  sparse::SiteSet s;
  s.grid = grid;
  for (int z = 0; z < grid.depth; ++z)
    for (int y = 0; y < grid.height; ++y)
      for (int x = 0; x < grid.width; ++x)
        if (u(rng) < density) s.coords.insert(s.coords.end(), {0, z, y, x});
  // Reverse pairs of sites so the order is not the key order.
  for (size_t i = 0; i + 8 <= s.coords.size(); i += 8)
    std::swap_ranges(s.coords.begin() + static_cast<long>(i),
                     s.coords.begin() + static_cast<long>(i + 4),
                     s.coords.begin() + static_cast<long>(i + 4));
  return s;
}

struct Case {
  int cin;
  int cout;
  bool submanifold;
  sparse::ConvGeometry geometry;
  float leaky_slope = 0.01f;
};

void run_case(const Case& c, const SparseConvTuning& tuning, unsigned seed) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  const sparse::SiteSet in_sites = random_sites({1, 7, 9, 11}, 0.3, rng);
  sparse::RulebookBuilder builder;
  sparse::SortedSites sorted;
  builder.sort(in_sites, sorted);
  sparse::Rulebook rb;
  sparse::SiteSet out_sites;
  if (c.submanifold) {
    builder.submanifold(in_sites, sorted, c.geometry, rb);
    out_sites = in_sites;
  } else {
    builder.strided(in_sites, c.geometry, rb, out_sites);
  }
  const int volume = c.geometry.volume();
  const int in_stride = c.cin + 3;  // rows wider than the channels read
  std::vector<float> features(static_cast<size_t>(in_sites.size() * in_stride));
  for (auto& v : features) v = u(rng);
  const float scale = 1.0f / std::sqrt(static_cast<float>(volume * c.cin));
  std::vector<float> weight(static_cast<size_t>(volume * c.cin * c.cout));
  for (auto& v : weight) v = u(rng) * scale;
  const BatchNorm bn = random_bn(c.cout, rng);

  SparseConv conv(context, {c.cin, in_stride, c.cout, volume, c.leaky_slope}, weight, bn,
                  "sparse_conv_test", tuning);
  rt::Buffer<float> in(context, features.size());
  in.write(context.queue(), features);
  rt::Buffer<int32_t> neighbors(context, rb.neighbors.size());
  neighbors.write(context.queue(), rb.neighbors);
  const size_t stride = static_cast<size_t>(conv.out_stride());
  const size_t n_out = static_cast<size_t>(rb.num_out);
  rt::Buffer<float> out(context, n_out * stride + 5);
  out.fill(context.queue(), NAN);
  conv.run(in, in_sites.size(), neighbors, rb.num_out, out);
  const auto device = out.read(context.queue(), n_out * stride);
  conv.run(in, in_sites.size(), neighbors, rb.num_out, out);
  EXPECT_EQ(out.read(context.queue(), n_out * stride), device) << "not deterministic";

  const auto expected =
      ref::sparse_conv(in_sites, features, in_stride, c.cin, out_sites, c.geometry, c.submanifold,
                       weight, c.cout, bn, c.leaky_slope);
  std::vector<float> actual(n_out * static_cast<size_t>(c.cout));
  for (size_t o = 0; o < n_out; ++o)
    for (size_t ch = 0; ch < stride; ++ch) {
      const float v = device[o * stride + ch];
      if (ch < static_cast<size_t>(c.cout))
        actual[o * static_cast<size_t>(c.cout) + ch] = v;
      else
        ASSERT_EQ(v, 0.0f) << "padding channel " << ch << " of site " << o;
    }
  EXPECT_GT(n_out, 0u);
  EXPECT_TRUE(test::all_near(actual, expected, kConvTolerance));
}

const sparse::ConvGeometry kCube{{3, 3, 3}, {1, 1, 1}, {1, 1, 1}};
const sparse::ConvGeometry kDown{{3, 3, 3}, {2, 2, 2}, {1, 1, 1}};
const sparse::ConvGeometry kLast{{3, 1, 1}, {2, 1, 1}, {0, 0, 0}};

const Case kCases[] = {
    {5, 13, true, kCube},   {4, 16, true, kCube},  {16, 17, true, kCube},  {3, 64, true, kCube},
    {64, 64, true, kCube},  {7, 32, false, kDown}, {16, 32, false, kDown}, {33, 9, false, kDown},
    {64, 64, false, kLast}, {11, 5, false, kLast},
};

TEST(SparseConv, MatchesReferenceWithDeviceTuning) {
  unsigned seed = 1;
  for (const Case& c : kCases) {
    SCOPED_TRACE("cin " + std::to_string(c.cin) + " cout " + std::to_string(c.cout) +
                 (c.submanifold ? " subm" : " strided"));
    run_case(c, sparse_conv_tuning(test::context().device()), seed++);
  }
}

// Every code path of the kernel: single sites, pairs, odd tails, split channel blocks.
TEST(SparseConv, MatchesReferenceWithOtherTilings) {
  const SparseConvTuning tunings[] = {
      {1, 1, false, 8}, {5, 2, true, 4}, {16, 8, false, 4}, {3, 4, true, 1}};
  unsigned seed = 50;
  for (const auto& t : tunings)
    for (const Case& c : {kCases[0], kCases[4], kCases[7], kCases[8]}) {
      SCOPED_TRACE("sites " + std::to_string(t.sites_per_item) + " blocks " +
                   std::to_string(t.max_blocks_per_item) + " pair " + std::to_string(t.pair_tile) +
                   " cin " + std::to_string(c.cin) + " cout " + std::to_string(c.cout));
      run_case(c, t, seed++);
    }
}

// The slope comes from the model config (network.leaky_relu_slope), not only the spec's 0.01.
TEST(SparseConv, OtherLeakySlope) {
  run_case({16, 17, true, kCube, 0.2f}, sparse_conv_tuning(test::context().device()), 77);
}

TEST(SparseConv, RejectsBadShapesAndBuffers) {
  auto& context = test::context();
  std::mt19937 rng(3);
  const BatchNorm bn = random_bn(8, rng);
  EXPECT_THROW(SparseConv(context, {4, 4, 8, 27}, std::vector<float>(10), bn, "bad"),
               std::invalid_argument);
  SparseConv conv(context, {4, 4, 8, 27}, std::vector<float>(27 * 4 * 8, 0.1f), bn, "ok");
  rt::Buffer<float> in(context, 40), out(context, 16);
  rt::Buffer<int32_t> nbr(context, 27);
  EXPECT_THROW(conv.run(in, 10, nbr, 2, out), std::invalid_argument);  // table too small
  EXPECT_NO_THROW(conv.run(in, 10, nbr, 0, out));
}

}  // namespace
}  // namespace cn3d
