// DCNv2 (spec §3) on the device against the plain planar reference (tests/reference), on odd
// shapes and seeded random data, for the CPU and the GPU schedule of the kernel and a few
// other tunables (all run on whatever device the tests use).
//
// Tolerance: the kernel accumulates K = 9 * Cin products in float (fixed order) against a
// double reference; with |input| <= 1, |weight| <= 0.1 and K <= 1152 the float rounding error
// stays below ~1e-5, so abs 1e-4 + rel 1e-4 is used (kTolerance); the 1024-channel case
// (K = 9216) uses 2e-4 + 2e-4. The bilinear blend is continuous in the offsets, so
// float-vs-double rounding of the sample position only moves results by the same order.
#include <gtest/gtest.h>

#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "host/ops/deform_conv2d.h"
#include "host/ops/feature_map.h"
#include "runtime/buffer.h"
#include "tests/reference/deform_conv2d.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/random.h"

namespace cn3d {
namespace {

constexpr test::Tolerance kTolerance{1e-4, 1e-4};

struct Case {
  int cin, cout, height, width;
  std::vector<float> input;        // planar [Cin][H][W]
  std::vector<float> offset_mask;  // planar [27][H][W]
  DeformConv2dParams params;
};

Case random_case(int cin, int cout, int height, int width, uint32_t seed, float max_offset,
                 bool bias, bool bn, bool leaky) {
  Case c{cin, cout, height, width, {}, {}, {}};
  const size_t plane = static_cast<size_t>(height) * width;
  c.input = test::random_vector(static_cast<size_t>(cin) * plane, seed, -1.0f, 1.0f);
  c.offset_mask = test::random_vector(27 * plane, seed + 1, -max_offset, max_offset);
  const auto logits = test::random_vector(9 * plane, seed + 2, -4.0f, 4.0f);
  std::copy(logits.begin(), logits.end(), c.offset_mask.begin() + 18 * static_cast<long>(plane));
  c.params.in_channels = cin;
  c.params.out_channels = cout;
  c.params.weight = test::random_vector(static_cast<size_t>(cout) * cin * 9, seed + 3, -0.1f, 0.1f);
  if (bias) c.params.bias = test::random_vector(static_cast<size_t>(cout), seed + 4, -0.5f, 0.5f);
  if (bn) {
    BatchNorm b;
    b.weight = test::random_vector(static_cast<size_t>(cout), seed + 5, 0.5f, 1.5f);
    b.bias = test::random_vector(static_cast<size_t>(cout), seed + 6, -0.2f, 0.2f);
    b.running_mean = test::random_vector(static_cast<size_t>(cout), seed + 7, -0.3f, 0.3f);
    b.running_var = test::random_vector(static_cast<size_t>(cout), seed + 8, 0.2f, 2.0f);
    c.params.batch_norm = b;
  }
  c.params.leaky_relu = leaky;
  return c;
}

// Sets the mask logits of every tap and pixel to `logit`.
void set_mask_logits(Case& c, float logit) {
  const size_t plane = static_cast<size_t>(c.height) * c.width;
  std::fill(c.offset_mask.begin() + 18 * static_cast<long>(plane), c.offset_mask.end(), logit);
}

// The reference output: DCNv2 (spec text), then folded BN and LeakyReLU.
std::vector<float> reference(const Case& c) {
  const ref::PlanarShape in{c.cin, c.height, c.width};
  auto out =
      ref::deform_conv2d_3x3(c.input, in, c.offset_mask, c.params.weight, c.cout, c.params.bias);
  std::vector<float> scale, shift;
  if (c.params.batch_norm) {
    const auto affine = fold_batch_norm(*c.params.batch_norm);
    scale = affine.scale;
    shift = affine.shift;
  }
  ref::affine_leaky_relu(out, {c.cout, c.height, c.width}, scale, shift, c.params.leaky_relu);
  return out;
}

// Runs the op on the test device; returns planar [Cout][H][W].
std::vector<float> run_device(const Case& c, const DeformConv2dTunables& tunables) {
  auto& context = test::context();
  DeformConv2d op(context, c.params, c.height, c.width, tunables);
  const auto in_blocked = planar_to_blocked(c.input, op.input_shape());
  const auto om_blocked = planar_to_blocked(c.offset_mask, op.offset_mask_shape());
  rt::Buffer<float> input(context, in_blocked.size());
  rt::Buffer<float> offset_mask(context, om_blocked.size());
  rt::Buffer<float> output(context, op.output_shape().padded_size());
  input.write(context.queue(), std::span<const float>(in_blocked));
  offset_mask.write(context.queue(), std::span<const float>(om_blocked));
  output.fill(context.queue(), std::nanf(""));  // every value must be written
  op.run(input, offset_mask, output);
  context.finish();
  const auto blocked = output.read(context.queue());
  // Padding channels of the output must be exactly zero.
  const auto shape = op.output_shape();
  for (int ch = c.cout; ch < shape.padded_channels(); ++ch)
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x)
        EXPECT_EQ(blocked[shape.index(ch, y, x)], 0.0f) << "padding channel " << ch;
  return blocked_to_planar(blocked, shape);
}

struct NamedTunables {
  std::string name;
  DeformConv2dTunables tunables;
};

void PrintTo(const NamedTunables& t, std::ostream* os) { *os << t.name; }

std::vector<NamedTunables> all_tunables() {
  DeformConv2dTunables cpu;   // struct defaults = the CPU entry
  rt::DeviceInfo gpu_device;  // only its type matters to the table
  gpu_device.type = CL_DEVICE_TYPE_GPU;
  const DeformConv2dTunables gpu = default_deform_conv2d_tunables(gpu_device);
  DeformConv2dTunables odd;  // tiles that do not divide the test shapes
  odd.co_tile = 24;
  odd.pix_tile = 3;
  odd.pix_sub = 3;
  odd.local_x = 2;
  odd.local_y = 3;
  odd.taps_per_block = 3;
  DeformConv2dTunables k_blocked;  // K blocked tap by tap, partial sums in private memory
  k_blocked.pix_tile = 12;
  k_blocked.pix_sub = 4;
  k_blocked.taps_per_block = 1;
  DeformConv2dTunables direct_wide;
  direct_wide.stage_columns = false;
  direct_wide.co_tile = 16;
  direct_wide.pix_sub = 3;
  direct_wide.local_z = 2;
  DeformConv2dTunables wide16;  // float16 accumulators (16-wide devices)
  wide16.co_tile = 32;
  wide16.vector = 16;
  DeformConv2dTunables odd16 = odd;  // and with tiles that do not divide the shapes
  odd16.co_tile = 48;
  odd16.vector = 16;
  DeformConv2dTunables direct16 = direct_wide;
  direct16.vector = 16;
  return {{"cpu", cpu},
          {"gpu", gpu},
          {"odd", odd},
          {"k_blocked", k_blocked},
          {"direct_wide", direct_wide},
          {"wide16", wide16},
          {"odd16", odd16},
          {"direct16", direct16}};
}

class DeformConv2dTest : public ::testing::TestWithParam<NamedTunables> {};

// Zero offsets and mask logit 40 (sigmoid(40) == 1.0f exactly in float): DCNv2 is the plain
// 3x3 conv, pad 1.
TEST_P(DeformConv2dTest, ZeroOffsetsMaskOneIsPlainConv) {
  Case c = random_case(13, 11, 7, 9, 11, 0.0f, true, false, false);
  ASSERT_EQ(1.0f / (1.0f + std::exp(-40.0f)), 1.0f);
  set_mask_logits(c, 40.0f);
  const auto expected = ref::plain_conv2d_3x3_pad1(c.input, {c.cin, c.height, c.width},
                                                   c.params.weight, c.cout, c.params.bias);
  EXPECT_TRUE(test::all_near(run_device(c, GetParam().tunables), expected, kTolerance));
  // The DCNv2 reference agrees with the plain conv in this case too (checks the reference).
  EXPECT_TRUE(test::all_near(reference(c), expected, {1e-6, 1e-6}));
}

// Offsets within +-2.5 pixels: samples cross pixel boundaries and the map edges everywhere.
TEST_P(DeformConv2dTest, RandomOffsetsAcrossPixelBoundaries) {
  const Case c = random_case(20, 24, 6, 11, 21, 2.5f, true, true, true);
  EXPECT_TRUE(test::all_near(run_device(c, GetParam().tunables), reference(c), kTolerance));
}

// Offsets up to 1.5x the map size: most samples fall off the map, some land anywhere in it.
TEST_P(DeformConv2dTest, LargeOffsets) {
  const Case c = random_case(9, 8, 5, 7, 31, 10.0f, true, true, false);
  EXPECT_TRUE(test::all_near(run_device(c, GetParam().tunables), reference(c), kTolerance));
}

// Sample points placed exactly on and just around every edge of the map: h and w in (-1, 0)
// (one row/column of neighbours outside), exactly -1 and exactly H or W (sample 0), in
// (H-1, H) and just past the edges, and exact integer positions inside.
TEST_P(DeformConv2dTest, SamplesOnAndOffEveryEdge) {
  Case c = random_case(11, 9, 5, 6, 41, 0.0f, true, false, true);
  const int H = c.height, W = c.width;
  const size_t plane = static_cast<size_t>(H) * W;
  const std::vector<double> rows = {-1.25,   -1.0,    -0.75,     -0.5,
                                    -0.001,  0.0,     2.0,       H - 1.0,
                                    H - 0.7, H - 0.5, H - 0.001, static_cast<double>(H),
                                    H + 0.2};
  const std::vector<double> cols = {-1.5,   -1.0,    -0.999,   -0.25,    0.0,
                                    1.5,    W - 1.0, W - 0.25, W - 0.01, static_cast<double>(W),
                                    W + 3.0};
  size_t k = 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      for (int t = 0; t < 9; ++t, ++k) {
        const double h = rows[k % rows.size()];
        const double w = cols[(k / 3) % cols.size()];
        const size_t pix = static_cast<size_t>(y) * W + x;
        c.offset_mask[(2 * t) * plane + pix] = static_cast<float>(h - (y - 1 + t / 3));
        c.offset_mask[(2 * t + 1) * plane + pix] = static_cast<float>(w - (x - 1 + t % 3));
      }
  EXPECT_TRUE(test::all_near(run_device(c, GetParam().tunables), reference(c), kTolerance));
}

// Mask logit -200: sigmoid is exactly 0 in float, so the output is the bias path only,
// BN(bias) then LeakyReLU, whatever the offsets.
TEST_P(DeformConv2dTest, MaskZeroLeavesBiasPath) {
  Case c = random_case(10, 13, 4, 5, 51, 3.0f, true, true, true);
  set_mask_logits(c, -200.0f);
  const auto affine = fold_batch_norm(*c.params.batch_norm);
  std::vector<float> expected(static_cast<size_t>(c.cout) * c.height * c.width);
  const size_t plane = static_cast<size_t>(c.height) * c.width;
  for (int co = 0; co < c.cout; ++co)
    for (size_t k = 0; k < plane; ++k) {
      const size_t ch = static_cast<size_t>(co);
      const float v = c.params.bias[ch] * affine.scale[ch] + affine.shift[ch];
      expected[ch * plane + k] = v > 0.0f ? v : 0.01f * v;
    }
  EXPECT_TRUE(test::all_near(run_device(c, GetParam().tunables), expected, {1e-6, 1e-6}));
}

// No bias, no BN, no activation; channel counts that are multiples of 8 and a 1x1 map.
TEST_P(DeformConv2dTest, NoBiasNoActivationAndTinyMaps) {
  const Case a = random_case(16, 16, 3, 17, 61, 1.5f, false, false, false);
  EXPECT_TRUE(test::all_near(run_device(a, GetParam().tunables), reference(a), kTolerance));
  const Case b = random_case(5, 3, 1, 1, 62, 0.8f, true, true, true);
  EXPECT_TRUE(test::all_near(run_device(b, GetParam().tunables), reference(b), kTolerance));
}

INSTANTIATE_TEST_SUITE_P(Tunables, DeformConv2dTest, ::testing::ValuesIn(all_tunables()),
                         [](const auto& param_info) { return param_info.param.name; });

// The production shape's channel count (128 -> 128) on a small map, default tunables.
TEST(DeformConv2d, ProductionChannelsDefaultTunables) {
  const Case c = random_case(128, 128, 9, 13, 71, 2.0f, true, true, true);
  const auto tunables = default_deform_conv2d_tunables(test::context().device());
  EXPECT_TRUE(test::all_near(run_device(c, tunables), reference(c), kTolerance));
}

// The widest backbone a model config allows (1024 channels): the staged column of a work-item
// is then 9 * 1024 * 8 pixels * 4 bytes = 288 KiB of private memory (PoCL: worker stack).
TEST(DeformConv2d, WidestInputChannels) {
  const Case c = random_case(1024, 8, 3, 10, 75, 1.5f, true, false, true);
  const auto tunables = default_deform_conv2d_tunables(test::context().device());
  EXPECT_TRUE(test::all_near(run_device(c, tunables), reference(c), {2e-4, 2e-4}));
}

TEST(DeformConv2d, DeterministicAcrossRuns) {
  const Case c = random_case(24, 16, 8, 10, 81, 2.0f, true, true, true);
  const auto tunables = default_deform_conv2d_tunables(test::context().device());
  const auto first = run_device(c, tunables);
  const auto second = run_device(c, tunables);
  ASSERT_EQ(first.size(), second.size());
  for (size_t i = 0; i < first.size(); ++i) ASSERT_EQ(first[i], second[i]) << "at " << i;
}

// The accumulator width changes how many output channels a vector holds, never the order of an
// output's sums: float8 and float16 give bit-identical maps (staged and direct schedules, a
// channel count that leaves the last tile part empty).
TEST(DeformConv2d, AccumulatorWidthsAgreeExactly) {
  const Case c = random_case(24, 40, 7, 11, 85, 2.0f, true, true, true);
  for (const bool staged : {true, false}) {
    DeformConv2dTunables t8;
    t8.stage_columns = staged;
    t8.co_tile = 32;
    DeformConv2dTunables t16 = t8;
    t16.vector = 16;
    EXPECT_EQ(run_device(c, t8), run_device(c, t16)) << (staged ? "staged" : "direct");
  }
}

TEST(DeformConv2d, RejectsBadParametersAndBuffers) {
  auto& context = test::context();
  Case c = random_case(8, 8, 4, 4, 91, 1.0f, true, false, true);
  DeformConv2dParams bad = c.params;
  bad.weight.pop_back();
  EXPECT_THROW(DeformConv2d(context, bad, 4, 4), std::invalid_argument);
  bad = c.params;
  bad.bias.resize(3);
  EXPECT_THROW(DeformConv2d(context, bad, 4, 4), std::invalid_argument);
  DeformConv2dTunables tunables;
  tunables.co_tile = 12;
  EXPECT_THROW(DeformConv2d(context, c.params, 4, 4, tunables), std::invalid_argument);
  tunables = {};
  tunables.taps_per_block = 2;
  EXPECT_THROW(DeformConv2d(context, c.params, 4, 4, tunables), std::invalid_argument);
  tunables = {};
  tunables.co_tile = 24;  // not a multiple of 16 floats
  tunables.vector = 16;
  EXPECT_THROW(DeformConv2d(context, c.params, 4, 4, tunables), std::invalid_argument);
  tunables.co_tile = 32;
  tunables.vector = 4;
  EXPECT_THROW(DeformConv2d(context, c.params, 4, 4, tunables), std::invalid_argument);
  DeformConv2d op(context, c.params, 4, 4);
  rt::Buffer<float> input(context, op.input_shape().padded_size());
  rt::Buffer<float> wrong_offsets(context, 27 * 16);  // planar size, not padded CHW8
  rt::Buffer<float> output(context, op.output_shape().padded_size());
  EXPECT_THROW(op.run(input, wrong_offsets, output), std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
