// ConvTranspose2d k2 s2 (kernels/conv_transpose2d.cl) against the plain planar reference on odd
// sizes and channel counts, with and without bias / BatchNorm / LeakyReLU and several tiles.
#include <gtest/gtest.h>

#include <random>
#include <span>

#include "host/ops/conv_transpose2d.h"
#include "host/ops/feature_map.h"
#include "tests/reference/conv_transpose2d.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/random.h"

namespace cn3d {
namespace {

// float32 accumulation of Cin <= 128 products of magnitude <= 0.1 vs the double reference.
constexpr test::Tolerance kTolerance{1e-5, 1e-5};

// Checks one case against the reference; `result`, when given, receives the blocked output.
void check_case(int cin, int cout, int height, int width, bool bias, bool bn, bool leaky,
                std::optional<ConvTranspose2dTunables> tunables, unsigned seed,
                std::vector<float>* result = nullptr) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  ConvTranspose2dParams p;
  p.in_channels = cin;
  p.out_channels = cout;
  p.weight = test::random_vector(static_cast<size_t>(cin) * cout * 4, rng, -0.1f, 0.1f);
  if (bias) p.bias = test::random_vector(static_cast<size_t>(cout), rng);
  if (bn) p.batch_norm = test::random_batch_norm(cout, rng);
  p.leaky_relu = leaky;
  const FeatureMapShape in_shape{cin, height, width};
  const auto planar = test::random_vector(static_cast<size_t>(cin) * height * width, rng);
  ConvTranspose2d deconv(context, p, tunables);
  const FeatureMapShape out_shape = deconv.output_shape(height, width);
  ASSERT_EQ(out_shape.height, 2 * height);
  ASSERT_EQ(out_shape.width, 2 * width);
  rt::Buffer<float> input(context, in_shape.padded_size());
  rt::Buffer<float> output(context, out_shape.padded_size());
  input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
  output.fill(context.queue(), 123.0f);
  deconv.run(input, height, width, output);
  const auto blocked = output.read(context.queue());
  for (int ch = cout; ch < out_shape.padded_channels(); ++ch)
    for (int y = 0; y < out_shape.height; ++y)
      for (int x = 0; x < out_shape.width; ++x)
        ASSERT_EQ(blocked[out_shape.index(ch, y, x)], 0.0f) << "padding channel " << ch;
  EXPECT_TRUE(test::all_near(blocked_to_planar(blocked, out_shape),
                             reference::conv_transpose2d(planar, height, width, p), kTolerance))
      << cin << " -> " << cout << " at " << height << "x" << width;
  if (result != nullptr) *result = blocked;
}

TEST(ConvTranspose2d, OddSizesEveryEpilogue) {
  unsigned seed = 1;
  for (bool bias : {false, true})
    for (bool bn : {false, true})
      for (bool leaky : {false, true})
        check_case(13, 19, 5, 7, bias, bn, leaky, std::nullopt, seed++);
}

TEST(ConvTranspose2d, TinyAndOtherTiles) {
  check_case(9, 8, 1, 1, false, true, true, std::nullopt, 20);
  check_case(9, 8, 3, 2, false, true, true, std::nullopt, 21);
  check_case(11, 21, 3, 9, true, true, true,
             ConvTranspose2dTunables{.tile_w = 3, .oc_blocks = 2, .local_x = 4}, 22);
}

// The accumulator width changes which vector holds an output, never the order of its sums:
// float8 and float16 give bit-identical maps (a channel count that leaves the last group's
// second vector all padding, and an odd width); and a float16 tile that does not divide the map
// matches the reference.
TEST(ConvTranspose2d, AccumulatorWidthsAgreeExactly) {
  for (const int cout : {40, 19}) {
    std::vector<float> float8, float16;
    check_case(24, cout, 5, 7, true, true, true,
               ConvTranspose2dTunables{.tile_w = 2, .oc_blocks = 4, .local_x = 8}, 40, &float8);
    check_case(24, cout, 5, 7, true, true, true,
               ConvTranspose2dTunables{.tile_w = 2, .oc_blocks = 4, .local_x = 8, .vector = 16}, 40,
               &float16);
    EXPECT_EQ(float8, float16) << cout << " channels";
  }
  check_case(11, 21, 3, 9, true, true, true,
             ConvTranspose2dTunables{.tile_w = 3, .oc_blocks = 2, .local_x = 4, .vector = 16}, 23);
}

TEST(ConvTranspose2d, BackboneChannels) {  // 128 -> 128 + BN + LeakyReLU, as deblocks.0.1/.2
  check_case(128, 128, 7, 9, false, true, true, std::nullopt, 30);
}

TEST(ConvTranspose2d, RejectsBadParams) {
  ConvTranspose2dParams p;
  p.in_channels = 4;
  p.out_channels = 4;
  p.weight.assign(4 * 4 * 4 - 1, 0.0f);
  EXPECT_THROW(ConvTranspose2d(test::context(), p), std::invalid_argument);
  p.weight.assign(4 * 4 * 4, 0.0f);
  p.bias.assign(5, 0.0f);
  EXPECT_THROW(ConvTranspose2d(test::context(), p), std::invalid_argument);
  p.bias.clear();
  EXPECT_THROW(
      ConvTranspose2d(test::context(), p, ConvTranspose2dTunables{.oc_blocks = 3, .vector = 16}),
      std::invalid_argument);
  EXPECT_THROW(ConvTranspose2d(test::context(), p, ConvTranspose2dTunables{.vector = 4}),
               std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
