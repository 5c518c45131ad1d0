// Conv2d (kernels/conv2d.cl) against the plain planar reference on odd shapes, channel counts
// that are not multiples of 8, every combination of bias / BatchNorm / LeakyReLU, and several
// register-tile shapes (so the border and tail paths of each are exercised).
#include <gtest/gtest.h>

#include <limits>
#include <random>
#include <span>

#include "host/ops/conv2d.h"
#include "host/ops/feature_map.h"
#include "tests/reference/conv2d.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/random.h"

namespace cn3d {
namespace {

// float32 accumulation of up to Cin * 9 products of magnitude <= 0.1 in a different order than
// the double reference: a few ulp of the partial sums.
constexpr test::Tolerance kConvTolerance{2e-5, 2e-5};
// Winograd F(4x4, 3x3): its transforms multiply by up to 5 (B^T), 8 (A^T) and 1/24 (G), which
// amplify the float32 rounding of the transformed sums (Lavin & Gray 2016); measured worst
// 5.1e-5 at 128 input channels (values ~1.4), so 5x the direct tolerance.
constexpr test::Tolerance kWinograd4Tolerance{1e-4, 1e-4};
// F(6x6, 3x3): constants up to 21/4 (B^T), 32 (A^T) and 1/90 (G); measured worst 7.5e-5 at
// 128 input channels (values ~1.4, BackboneChannels), 1.5x F(4x4)'s, hence 1.5x its tolerance.
constexpr test::Tolerance kWinograd6Tolerance{1.5e-4, 1.5e-4};

test::Tolerance tolerance_for(const Conv2d& conv, int kernel_size) {
  if (kernel_size != 3 || conv.tunables().algorithm != Conv2dAlgorithm::kWinograd)
    return kConvTolerance;
  switch (conv.tunables().winograd_tile) {
    case 4:
      return kWinograd4Tolerance;
    case 6:
      return kWinograd6Tolerance;
    default:
      return kConvTolerance;
  }
}

struct Case {
  int cin, cout, k, height, width;
  bool bias, bn, leaky;
};

Conv2dParams random_params(const Case& c, std::mt19937& rng) {
  Conv2dParams p;
  p.in_channels = c.cin;
  p.out_channels = c.cout;
  p.kernel_size = c.k;
  p.weight = test::random_vector(static_cast<size_t>(c.cout) * c.cin * c.k * c.k, rng, -0.1f, 0.1f);
  if (c.bias) p.bias = test::random_vector(static_cast<size_t>(c.cout), rng);
  if (c.bn) p.batch_norm = test::random_batch_norm(c.cout, rng);
  p.leaky_relu = c.leaky;
  return p;
}

// A random input map of the case's shape, CHW8 on the device (for the exact-agreement tests).
rt::Buffer<float> random_input(const Case& c, std::mt19937& rng) {
  auto& context = test::context();
  const FeatureMapShape in_shape{c.cin, c.height, c.width};
  const auto planar = test::random_vector(static_cast<size_t>(c.cin) * c.height * c.width, rng);
  rt::Buffer<float> input(context, in_shape.padded_size());
  input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
  return input;
}

// Runs the device conv on a random input; returns (device planar, reference planar, device
// padding channels all exactly zero).
void check_case(const Case& c, std::optional<Conv2dTunables> tunables, unsigned seed) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  const Conv2dParams params = random_params(c, rng);
  const FeatureMapShape in_shape{c.cin, c.height, c.width};
  const auto planar = test::random_vector(static_cast<size_t>(c.cin) * c.height * c.width, rng);
  Conv2d conv(context, params, tunables);
  const FeatureMapShape out_shape = conv.output_shape(c.height, c.width);
  rt::Buffer<float> input(context, in_shape.padded_size());
  rt::Buffer<float> output(context, out_shape.padded_size());
  input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
  output.fill(context.queue(), 123.0f);  // every value, padding included, must be written
  conv.run(input, c.height, c.width, output);
  const auto blocked = output.read(context.queue());
  for (int ch = c.cout; ch < out_shape.padded_channels(); ++ch)
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x)
        ASSERT_EQ(blocked[out_shape.index(ch, y, x)], 0.0f) << "padding channel " << ch;
  const auto expected = reference::conv2d(planar, c.height, c.width, params);
  EXPECT_TRUE(
      test::all_near(blocked_to_planar(blocked, out_shape), expected, tolerance_for(conv, c.k)))
      << "cin " << c.cin << " cout " << c.cout << " k " << c.k << " " << c.height << "x" << c.width;
}

// Every algorithm, explicitly (independent of the device's defaults): direct, Winograd
// F(2x2, 3x3), F(4x4, 3x3) and F(6x6, 3x3) (a 1x1 conv always runs direct), F(4x4, 3x3)
// with the float16 GEMM tile of 16-wide devices (it runs on any device, only slower), and
// F(4x4, 3x3) in bands of one tile row (a budget of 1 byte).
const Conv2dTunables kAlgorithms[] = {
    {.tile_w = 4, .oc_blocks = 2, .local_x = 8, .algorithm = Conv2dAlgorithm::kDirect},
    {.tile_w = 2, .oc_blocks = 4, .local_x = 8, .algorithm = Conv2dAlgorithm::kWinograd},
    {.tile_w = 2,
     .oc_blocks = 4,
     .local_x = 8,
     .algorithm = Conv2dAlgorithm::kWinograd,
     .winograd_tile = 4},
    {.tile_w = 2,
     .oc_blocks = 4,
     .local_x = 8,
     .algorithm = Conv2dAlgorithm::kWinograd,
     .winograd_tile = 6},
    {.tile_w = 2,
     .oc_blocks = 8,
     .local_x = 8,
     .algorithm = Conv2dAlgorithm::kWinograd,
     .winograd_tile = 4,
     .gemm_vector = 16},
    {.tile_w = 2,
     .oc_blocks = 4,
     .local_x = 8,
     .algorithm = Conv2dAlgorithm::kWinograd,
     .winograd_tile = 4,
     .winograd_band_bytes = 1}};

TEST(Conv2d, OddShapesEveryEpilogue) {
  unsigned seed = 1;
  for (const auto& tunables : kAlgorithms)
    for (bool bias : {false, true})
      for (bool bn : {false, true})
        for (bool leaky : {false, true}) {
          check_case({5, 11, 3, 7, 9, bias, bn, leaky}, tunables, seed++);
          check_case({13, 3, 1, 5, 11, bias, bn, leaky}, tunables, seed++);
        }
}

// Winograd: partial 2x2 / 4x4 tiles on the bottom and right; direct: maps narrower than the tile.
TEST(Conv2d, TinyMapsNarrowerThanTheTile) {
  unsigned seed = 100;
  for (const auto& tunables : kAlgorithms)
    for (int w : {1, 2, 3, 5, 6})
      for (int h : {1, 2, 3}) check_case({9, 17, 3, h, w, true, false, true}, tunables, seed++);
}

TEST(Conv2d, OffsetConvShape) {  // the DCN offset conv: 128 -> 27, bias, no BN / activation
  for (const auto& tunables : kAlgorithms)
    check_case({128, 27, 3, 9, 13, true, false, false}, tunables, 7);
}

TEST(Conv2d, BackboneChannels) {  // 128 -> 128 with BN + LeakyReLU at a small odd size
  for (const auto& tunables : kAlgorithms)
    check_case({128, 128, 3, 11, 21, false, true, true}, tunables, 8);
}

TEST(Conv2d, DeviceDefaults) {  // whatever default_conv2d_tunables picks for this device
  check_case({20, 19, 3, 8, 15, true, true, true}, std::nullopt, 9);
  check_case({20, 19, 1, 8, 15, true, false, false}, std::nullopt, 10);
}

TEST(Conv2d, EveryTileShape) {
  // Each shape is a separate JIT build (~2 s cold), so a few that cover 1, odd and even tiles.
  const int shapes[][2] = {{1, 1}, {3, 3}, {6, 2}, {8, 1}};
  for (const auto& [tile_w, oc_blocks] : shapes)
    check_case({12, 30, 3, 6, 17, true, true, true},
               Conv2dTunables{.tile_w = tile_w, .oc_blocks = oc_blocks, .local_x = 4},
               200u + static_cast<unsigned>(tile_w * 4 + oc_blocks));
  check_case({12, 30, 1, 6, 17, true, false, true},
             Conv2dTunables{.tile_w = 3, .oc_blocks = 3, .local_x = 2}, 300);
  check_case(
      {12, 30, 3, 6, 17, true, true, true},
      Conv2dTunables{
          .tile_w = 3, .oc_blocks = 3, .local_x = 4, .algorithm = Conv2dAlgorithm::kWinograd},
      301);
}

// Wider than Conv2d::kWinogradChunkChannels: the GEMM + output transform run in several passes,
// the last one partial (300 channels = 38 blocks: chunks of 16, 16, 6; with 3 blocks per
// work-item chunks of 15, 15, 8 and a padded last group).
TEST(Conv2d, WinogradChunksWideConvs) {
  check_case({12, 300, 3, 5, 7, true, true, true}, kAlgorithms[1], 500);
  check_case({12, 300, 3, 5, 7, true, true, true}, kAlgorithms[2], 502);
  check_case(
      {12, 300, 3, 5, 7, true, true, true},
      Conv2dTunables{
          .tile_w = 2, .oc_blocks = 3, .local_x = 8, .algorithm = Conv2dAlgorithm::kWinograd},
      501);
}

// Bands of tile rows change which launch computes a tile, never its sums: one band, bands of one
// tile row and of a budget that leaves a shorter last band give bit-identical maps, with partial
// tiles at the bottom and right, F(2x2, 3x3) and F(6x6, 3x3) too, and a conv wider than one
// GEMM chunk.
TEST(Conv2d, WinogradBandsAgreeExactly) {
  auto& context = test::context();
  for (const int m : {2, 4, 6})
    for (const Case& c :
         {Case{20, 19, 3, 23, 13, true, true, true}, Case{12, 300, 3, 17, 9, true, false, true}}) {
      std::mt19937 rng(900);
      const Conv2dParams params = random_params(c, rng);
      const rt::Buffer<float> input = random_input(c, rng);
      // V + M of one tile row at these shapes: some KiB; 3 rows' worth leaves a shorter last band.
      const int tiles_w = (c.width + m - 1) / m;
      const size_t row_bytes =
          static_cast<size_t>((m + 2) * (m + 2)) * static_cast<size_t>(tiles_w) * sizeof(float) *
          (static_cast<size_t>((c.cin + 7) / 8) * 8 +
           static_cast<size_t>(std::min((c.cout + 7) / 8, Conv2d::kWinogradChunkChannels / 8)) * 8);
      std::vector<std::vector<float>> results;
      for (const size_t band : {size_t{0}, size_t{1}, 3 * row_bytes}) {
        Conv2d conv(context, params,
                    Conv2dTunables{.tile_w = 2,
                                   .oc_blocks = 4,
                                   .local_x = 8,
                                   .algorithm = Conv2dAlgorithm::kWinograd,
                                   .winograd_tile = m,
                                   .winograd_band_bytes = band});
        rt::Buffer<float> output(context, conv.output_shape(c.height, c.width).padded_size());
        conv.run(input, c.height, c.width, output);
        results.push_back(output.read(context.queue()));
      }
      EXPECT_EQ(results[0], results[1])
          << "F(" << m << ") " << c.cout << " ch: whole vs 1-row bands";
      EXPECT_EQ(results[0], results[2])
          << "F(" << m << ") " << c.cout << " ch: whole vs 3-row bands";
    }
}

// The GEMM tile changes which work-item computes an output, never the order of its sums: float8
// and float16 accumulators, 4 or 8 blocks per work-item (and a conv narrower than the tile, whose
// blocks per work-item are cut to its own) give bit-identical maps.
TEST(Conv2d, WinogradGemmTilesAgreeExactly) {
  auto& context = test::context();
  for (const Case& c :
       {Case{40, 70, 3, 9, 13, true, true, true}, Case{24, 27, 3, 7, 10, true, false, false}}) {
    std::mt19937 rng(700);
    const Conv2dParams params = random_params(c, rng);
    const rt::Buffer<float> input = random_input(c, rng);
    std::vector<std::vector<float>> results;
    for (const auto& [oc_blocks, vector] : {std::pair{4, 8}, std::pair{8, 8}, std::pair{8, 16}}) {
      Conv2d conv(context, params,
                  Conv2dTunables{.tile_w = 2,
                                 .oc_blocks = oc_blocks,
                                 .local_x = 8,
                                 .algorithm = Conv2dAlgorithm::kWinograd,
                                 .winograd_tile = 4,
                                 .gemm_vector = vector});
      rt::Buffer<float> output(context, conv.output_shape(c.height, c.width).padded_size());
      conv.run(input, c.height, c.width, output);
      results.push_back(output.read(context.queue()));
    }
    EXPECT_EQ(results[0], results[1]) << c.cout << " channels: 4 vs 8 blocks per work-item";
    EXPECT_EQ(results[1], results[2]) << c.cout << " channels: float8 vs float16 accumulators";
  }
}

TEST(Conv2d, ReserveAllocatesTheWinogradScratchUpFront) {
  auto& context = test::context();
  std::mt19937 rng(600);
  const Conv2dParams params = random_params({16, 16, 3, 8, 9, true, false, true}, rng);
  Conv2d winograd(context, params, kAlgorithms[1]);
  EXPECT_GT(winograd.reserve(8, 9), 0u);
  rt::Buffer<float> input(context, FeatureMapShape{16, 8, 9}.padded_size());
  rt::Buffer<float> output(context, FeatureMapShape{16, 8, 9}.padded_size());
  input.fill(context.queue(), 0.5f);
  const size_t allocations = context.allocation_count();
  winograd.run(input, 8, 9, output);
  winograd.run(input, 5, 5, output);  // smaller: reuses the scratch
  context.finish();
  EXPECT_EQ(context.allocation_count(), allocations);
  Conv2d direct(context, params, kAlgorithms[0]);
  EXPECT_EQ(direct.reserve(8, 9), 0u);
}

// Every Winograd conv of a context shares one scratch (rt::Context::scratch): its size is the
// largest conv's, not the sum, and running another conv in between changes nothing.
TEST(Conv2d, WinogradConvsShareTheContextScratch) {
  rt::Context context(test::context().device());
  std::mt19937 rng(610);
  const Conv2dParams small = random_params({16, 16, 3, 8, 9, true, false, true}, rng);
  const Conv2dParams wide = random_params({12, 300, 3, 11, 13, true, true, true}, rng);
  Conv2d a(context, small, kAlgorithms[1]), b(context, wide, kAlgorithms[1]);
  const size_t need_a = a.reserve(8, 9), need_b = b.reserve(11, 13);
  EXPECT_EQ(context.scratch_bytes(), std::max(need_a, need_b));
  const FeatureMapShape in_a_shape{16, 8, 9}, in_b_shape{12, 11, 13};
  const FeatureMapShape out_a_shape{16, 8, 9}, out_b_shape{300, 11, 13};
  const auto planar_a = test::random_vector(static_cast<size_t>(16 * 8 * 9), rng);
  const auto planar_b = test::random_vector(static_cast<size_t>(12 * 11 * 13), rng);
  rt::Buffer<float> in_a(context, in_a_shape.padded_size()),
      in_b(context, in_b_shape.padded_size());
  rt::Buffer<float> out_a(context, out_a_shape.padded_size());
  rt::Buffer<float> out_b(context, out_b_shape.padded_size());
  in_a.write(context.queue(), std::span<const float>(planar_to_blocked(planar_a, in_a_shape)));
  in_b.write(context.queue(), std::span<const float>(planar_to_blocked(planar_b, in_b_shape)));
  a.run(in_a, 8, 9, out_a);
  const auto first = out_a.read(context.queue());
  b.run(in_b, 11, 13, out_b);
  a.run(in_a, 8, 9, out_a);
  const auto second = out_a.read(context.queue());
  EXPECT_EQ(second, first) << "the other conv's use of the scratch changed this one's result";
  EXPECT_TRUE(test::all_near(blocked_to_planar(second, out_a_shape),
                             reference::conv2d(planar_a, 8, 9, small), kConvTolerance));
  EXPECT_TRUE(test::all_near(blocked_to_planar(out_b.read(context.queue()), out_b_shape),
                             reference::conv2d(planar_b, 11, 13, wide), kConvTolerance));
  EXPECT_EQ(context.scratch_bytes(), std::max(need_a, need_b));
}

TEST(Conv2d, WinogradWeightTransform) {  // U = G g G^T of a one-hot 3x3 kernel, by hand
  std::vector<float> g(9, 0.0f);
  g[4] = 1.0f;  // centre tap: G e1 = (0, .5, -.5, 0), so U = outer product of it with itself
  const auto u = winograd_weight_transform(g, 1, 1);
  const float col[4] = {0.0f, 0.5f, -0.5f, 0.0f};
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_FLOAT_EQ(u[static_cast<size_t>(i * 4 + j)], col[i] * col[j]);
  EXPECT_THROW(winograd_weight_transform(g, 2, 1), std::invalid_argument);
  // F(4, 3): G e1 = (0, -1/6, 1/6, 1/12, -1/12, 0).
  const auto u4 = winograd_weight_transform(g, 1, 1, 4);
  const double col4[6] = {0.0, -1.0 / 6, 1.0 / 6, 1.0 / 12, -1.0 / 12, 0.0};
  ASSERT_EQ(u4.size(), 36u);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j)
      EXPECT_FLOAT_EQ(u4[static_cast<size_t>(i * 6 + j)], static_cast<float>(col4[i] * col4[j]));
  // F(6, 3): G e1 = (0, -2/9, 2/9, 1/45, -1/45, 16/45, -16/45, 0).
  const auto u6 = winograd_weight_transform(g, 1, 1, 6);
  const double col6[8] = {0.0, -2.0 / 9, 2.0 / 9, 1.0 / 45, -1.0 / 45, 16.0 / 45, -16.0 / 45, 0.0};
  ASSERT_EQ(u6.size(), 64u);
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j)
      EXPECT_FLOAT_EQ(u6[static_cast<size_t>(i * 8 + j)], static_cast<float>(col6[i] * col6[j]));
  EXPECT_THROW(winograd_weight_transform(g, 1, 1, 3), std::invalid_argument);
}

// pack_winograd against winograd_weight_transform (the same transform, so bit-equal without a
// BatchNorm scale): every element of the span is written, the padding channels with zeros, on
// odd shapes and on a conv large enough to be packed on two threads.
TEST(Conv2d, PackWinogradWritesTheTransformAndZeroPadding) {
  struct Shape {
    int out, in, oc_blocks, tile;
  };
  for (const Shape s : {Shape{27, 13, 3, 6}, Shape{20, 9, 1, 4}, Shape{5, 3, 2, 2},
                        Shape{130, 128, 8, 4}}) {  // 130 x 128 >= 16384 pairs: two threads
    SCOPED_TRACE(testing::Message() << s.out << " <- " << s.in << ", oc_blocks " << s.oc_blocks
                                    << ", F(" << s.tile << ", 3)");
    Conv2dParams p;
    p.in_channels = s.in;
    p.out_channels = s.out;
    p.weight = test::random_vector(static_cast<size_t>(s.out) * s.in * 9, 77u, -1.0f, 1.0f);
    std::vector<float> packed(winograd_weight_count(p, s.oc_blocks, s.tile),
                              std::numeric_limits<float>::quiet_NaN());
    const PackedConv2d rest = pack_winograd(p, s.oc_blocks, s.tile, packed);
    EXPECT_TRUE(rest.weight.empty());
    const auto u = winograd_weight_transform(p.weight, s.out, s.in, s.tile);
    const int positions = (s.tile + 2) * (s.tile + 2);
    const int group_channels = s.oc_blocks * 8, padded_in = (s.in + 7) / 8 * 8;
    ASSERT_EQ(packed.size(), static_cast<size_t>(positions) * rest.groups * padded_in *
                                 static_cast<size_t>(group_channels));
    size_t i = 0, mismatches = 0;  // walks [xi][group][ci][oc], the packed order
    for (int xi = 0; xi < positions; ++xi)
      for (int group = 0; group < rest.groups; ++group)
        for (int ci = 0; ci < padded_in; ++ci)
          for (int oc = 0; oc < group_channels; ++oc, ++i) {
            const int co = group * group_channels + oc;
            const float expected =
                co < s.out && ci < s.in
                    ? u[(static_cast<size_t>(xi) * s.out + co) * s.in + static_cast<size_t>(ci)]
                    : 0.0f;
            if (!(packed[i] == expected)) ++mismatches;  // NaN (unwritten) counts too
          }
    EXPECT_EQ(mismatches, 0u);
    std::vector<float> short_span(packed.size() - 1);
    EXPECT_THROW(pack_winograd(p, s.oc_blocks, s.tile, short_span), std::invalid_argument);
  }
  Conv2dParams one_by_one;
  one_by_one.in_channels = 8;
  one_by_one.out_channels = 8;
  one_by_one.kernel_size = 1;
  one_by_one.weight.assign(64, 0.5f);
  EXPECT_THROW(winograd_weight_count(one_by_one, 1, 4), std::invalid_argument);
}

TEST(Conv2d, RejectsBadParams) {
  Conv2dParams p;
  p.in_channels = 4;
  p.out_channels = 4;
  p.kernel_size = 3;
  p.weight.assign(4 * 4 * 9 - 1, 0.0f);
  EXPECT_THROW(Conv2d(test::context(), p), std::invalid_argument);
  p.weight.assign(4 * 4 * 9, 0.0f);
  p.kernel_size = 5;
  EXPECT_THROW(Conv2d(test::context(), p), std::invalid_argument);
  p.kernel_size = 3;
  p.bias.assign(3, 0.0f);
  EXPECT_THROW(Conv2d(test::context(), p), std::invalid_argument);
  p.bias.clear();
  EXPECT_THROW(Conv2d(test::context(), p,
                      Conv2dTunables{.algorithm = Conv2dAlgorithm::kWinograd, .gemm_vector = 12}),
               std::invalid_argument);
  Conv2d conv(test::context(), p);
  rt::Buffer<float> small(test::context(), 8 * 3 * 3 - 1);
  rt::Buffer<float> out(test::context(), 8 * 3 * 3);
  EXPECT_THROW(conv.run(small, 3, 3, out), std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
