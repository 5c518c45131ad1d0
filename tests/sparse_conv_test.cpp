// The device sparse conv (host/ops/sparse_conv + kernels/sparse_conv.cl) and the pair-list
// kernel that bench/sparse_encoder_bench measures against it (kernels/sparse_conv_pairs.cl)
// against the plain reference (tests/reference/sparse_conv) on random sparse tensors with odd
// channel counts.
#include <gtest/gtest.h>

#include <random>

#include "host/ops/sparse_conv.h"
#include "host/ops/sparse_conv_pairs.h"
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

// A random layer: input sites on a 7 x 9 x 11 grid, their rulebook and output sites, input
// rows wider than the channels read, and weights [K][cin][cout].
struct Layer {
  sparse::SiteSet in_sites, out_sites;
  sparse::Rulebook rb;
  int in_stride = 0;
  std::vector<float> features, weight;
};

Layer random_layer(const Case& c, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Layer layer;
  layer.in_sites = random_sites({1, 7, 9, 11}, 0.3, rng);
  sparse::RulebookBuilder builder;
  sparse::SortedSites sorted;
  builder.sort(layer.in_sites, sorted);
  if (c.submanifold) {
    builder.submanifold(layer.in_sites, sorted, c.geometry, layer.rb);
    layer.out_sites = layer.in_sites;
  } else {
    builder.strided(layer.in_sites, c.geometry, layer.rb, layer.out_sites);
  }
  const int volume = c.geometry.volume();
  layer.in_stride = c.cin + 3;
  layer.features.resize(static_cast<size_t>(layer.in_sites.size() * layer.in_stride));
  for (auto& v : layer.features) v = u(rng);
  const float scale = 1.0f / std::sqrt(static_cast<float>(volume * c.cin));
  layer.weight.resize(static_cast<size_t>(volume * c.cin * c.cout));
  for (auto& v : layer.weight) v = u(rng) * scale;
  return layer;
}

// device: [sites][stride] rows, channels past cout exactly 0; expected: [sites][cout].
void expect_matches(const std::vector<float>& device, size_t stride, int cout,
                    const std::vector<float>& expected) {
  const size_t n_out = device.size() / stride, channels = static_cast<size_t>(cout);
  std::vector<float> actual(n_out * channels);
  for (size_t o = 0; o < n_out; ++o)
    for (size_t ch = 0; ch < stride; ++ch) {
      const float v = device[o * stride + ch];
      if (ch < channels)
        actual[o * channels + ch] = v;
      else
        ASSERT_EQ(v, 0.0f) << "padding channel " << ch << " of site " << o;
    }
  EXPECT_GT(n_out, 0u);
  EXPECT_TRUE(test::all_near(actual, expected, kConvTolerance));
}

void run_case(const Case& c, const SparseConvTuning& tuning, unsigned seed) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  const Layer layer = random_layer(c, rng);
  const auto& [in_sites, out_sites, rb, in_stride, features, weight] = layer;
  const int volume = c.geometry.volume();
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
  expect_matches(device, stride, c.cout, expected);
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

// Every code path of the kernel: single sites, pairs, odd tails, split channel blocks, and the
// float16 accumulators of 16-wide devices (which fall back to float8 on odd block counts).
TEST(SparseConv, MatchesReferenceWithOtherTilings) {
  const SparseConvTuning tunings[] = {
      {1, 1, false, 8},     {5, 2, true, 4},     {16, 8, false, 4},   {3, 4, true, 1},
      {16, 8, true, 4, 16}, {5, 2, true, 4, 16}, {3, 4, false, 1, 16}};
  unsigned seed = 50;
  for (const auto& t : tunings)
    for (const Case& c : {kCases[0], kCases[4], kCases[7], kCases[8]}) {
      SCOPED_TRACE("sites " + std::to_string(t.sites_per_item) + " blocks " +
                   std::to_string(t.max_blocks_per_item) + " pair " + std::to_string(t.pair_tile) +
                   " vector " + std::to_string(t.vector) + " cin " + std::to_string(c.cin) +
                   " cout " + std::to_string(c.cout));
      run_case(c, t, seed++);
    }
}

// The accumulator width and the tile change which work-item computes an output, never the order
// of its sums: every tiling gives the same bits as one site and one block per work-item.
TEST(SparseConv, TilingsAgreeExactly) {
  auto& context = test::context();
  for (const Case& c : {kCases[4], kCases[6], kCases[8]}) {
    std::mt19937 rng(90);
    const Layer layer = random_layer(c, rng);
    const BatchNorm bn = random_bn(c.cout, rng);
    rt::Buffer<float> in(context, layer.features.size());
    in.write(context.queue(), layer.features);
    rt::Buffer<int32_t> neighbors(context, layer.rb.neighbors.size());
    neighbors.write(context.queue(), layer.rb.neighbors);
    std::vector<std::vector<float>> results;
    for (const SparseConvTuning& t :
         {SparseConvTuning{1, 1, false, 8, 8}, SparseConvTuning{16, 8, false, 4, 8},
          SparseConvTuning{16, 8, true, 4, 16}, SparseConvTuning{5, 2, true, 4, 16}}) {
      SparseConv conv(context, {c.cin, layer.in_stride, c.cout, c.geometry.volume()}, layer.weight,
                      bn, "tilings", t);
      rt::Buffer<float> out(context, static_cast<size_t>(layer.rb.num_out) * conv.out_stride());
      conv.run(in, layer.in_sites.size(), neighbors, layer.rb.num_out, out);
      results.push_back(out.read(context.queue()));
    }
    for (size_t i = 1; i < results.size(); ++i)
      EXPECT_EQ(results[i], results[0])
          << "tiling " << i << ", cin " << c.cin << " cout " << c.cout;
  }
}

// The slope comes from the model config (network.leaky_relu_slope), not only the spec's 0.01.
TEST(SparseConv, OtherLeakySlope) {
  run_case({16, 17, true, kCube, 0.2f}, sparse_conv_tuning(test::context().device()), 77);
}

// kernels/sparse_conv_pairs.cl: one launch per kernel offset over that offset's (input,
// output) pairs, accumulating onto outputs that hold the bias. The reference with BatchNorm
// reduced to "+ bias" (gamma 1, mean 0, var 1, eps 0) and slope 1 (no activation) is the same sum.
void run_pairs_case(const Case& c, int sites_per_item, unsigned seed) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  const Layer layer = random_layer(c, rng);
  const int volume = c.geometry.volume();
  const int cout8 = (c.cout + 7) / 8;
  const size_t padded = static_cast<size_t>(cout8) * 8;
  BatchNorm plus_bias;
  plus_bias.eps = 0.0f;
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (int ch = 0; ch < c.cout; ++ch) {
    plus_bias.weight.push_back(1.0f);
    plus_bias.bias.push_back(u(rng));
    plus_bias.running_mean.push_back(0.0f);
    plus_bias.running_var.push_back(1.0f);
  }

  const size_t n_out = static_cast<size_t>(layer.rb.num_out);
  std::vector<float> initial(n_out * padded, 0.0f);
  for (size_t o = 0; o < n_out; ++o)
    for (int ch = 0; ch < c.cout; ++ch)
      initial[o * padded + static_cast<size_t>(ch)] = plus_bias.bias[static_cast<size_t>(ch)];
  rt::Buffer<float> in(context, layer.features.size());
  in.write(context.queue(), layer.features);
  rt::Buffer<float> out(context, initial.size());
  out.write(context.queue(), initial);
  SparseConvPairLists conv(context, layer.rb.neighbors, layer.rb.num_out, volume, c.cin,
                           layer.in_stride, c.cout, layer.weight, sites_per_item);
  conv.enqueue(in, out);
  const auto device = out.read(context.queue(), initial.size());

  const auto expected =
      ref::sparse_conv(layer.in_sites, layer.features, layer.in_stride, c.cin, layer.out_sites,
                       c.geometry, c.submanifold, layer.weight, c.cout, plus_bias, 1.0);
  expect_matches(device, padded, c.cout, expected);
}

TEST(SparseConvPairs, MatchesReference) {
  unsigned seed = 100;
  for (const int sites : {1, 16, 5})
    for (const Case& c : {kCases[0], kCases[2], kCases[5], kCases[9]}) {
      SCOPED_TRACE("sites " + std::to_string(sites) + " cin " + std::to_string(c.cin) + " cout " +
                   std::to_string(c.cout) + (c.submanifold ? " subm" : " strided"));
      run_pairs_case(c, sites, seed++);
    }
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
