// The head (host/ops/head.h: wide 3x3 conv + per-module 1x1 + activation, planar outputs)
// against the per-module plain reference, for both variants with C = 1 and C = 3.
#include <gtest/gtest.h>

#include <random>
#include <span>
#include <utility>
#include <vector>

#include "host/ops/feature_map.h"
#include "host/ops/head.h"
#include "runtime/arena.h"
#include "tests/reference/head.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/random.h"

namespace cn3d {
namespace {

// Two float32 convs (up to 9 * 128 and 128 terms) and a sigmoid / tanh vs the double reference.
// The centred offset's sigmoid − 0.5 loses no more (its values are at most 0.5 in magnitude).
constexpr test::Tolerance kTolerance{3e-5, 3e-5};

std::vector<HeadModuleParams> random_modules(HeadVariant variant, int classes, int in, int hidden,
                                             std::mt19937& rng) {
  auto modules = head_module_shapes(variant, classes, in, hidden);
  for (auto& m : modules) {
    const auto h = static_cast<size_t>(hidden), o = static_cast<size_t>(m.out_channels);
    m.hidden_weight = test::random_vector(h * static_cast<size_t>(in) * 9, rng, -0.1f, 0.1f);
    m.hidden_bias = test::random_vector(h, rng, -0.5f, 0.5f);
    m.out_weight = test::random_vector(o * h, rng, -0.3f, 0.3f);
    m.out_bias = test::random_vector(o, rng);
  }
  return modules;
}

// centred_offsets: dx, dy with the centred activation (decode.xy_offset "centred").
void check_head(HeadVariant variant, int classes, int in, int hidden, int height, int width,
                unsigned seed, bool centred_offsets = false) {
  auto& context = test::context();
  std::mt19937 rng(seed);
  auto modules = random_modules(variant, classes, in, hidden, rng);
  if (centred_offsets)
    for (auto& m : modules)
      if (m.name == "xy_pred" || m.name == "reg_pred")
        m.activations[0] = m.activations[1] = HeadActivation::kCentredSigmoid;
  const auto planar = test::random_vector(static_cast<size_t>(in) * height * width, rng);
  rt::BufferArena arena;
  Head head(context, modules, height, width, arena);
  arena.allocate(context);
  const FeatureMapShape in_shape{in, height, width};
  rt::Buffer<float> input(context, in_shape.padded_size());
  input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
  head.run(input);
  ASSERT_EQ(head.module_count(), static_cast<int>(modules.size()));
  for (size_t m = 0; m < modules.size(); ++m) {
    const int index = static_cast<int>(m);
    EXPECT_EQ(head.module_name(index), modules[m].name);
    EXPECT_EQ(head.module_index(modules[m].name), index);
    EXPECT_EQ(head.out_channels(index), modules[m].out_channels);
    const auto actual = head.output(index).read(context.queue());
    EXPECT_TRUE(test::all_near(actual, reference::head_module(planar, height, width, modules[m]),
                               kTolerance))
        << "module " << modules[m].name << ", C = " << classes;
  }
}

TEST(Head, ModuleShapes) {
  const auto split = head_module_shapes(HeadVariant::kSplit, 3);
  ASSERT_EQ(split.size(), 6u);
  EXPECT_EQ(split[0].name, "center_pred");
  EXPECT_EQ(split[0].out_channels, 3);
  EXPECT_EQ(split[3].name, "dim_pred");
  EXPECT_EQ(split[3].activations, std::vector<HeadActivation>(3, HeadActivation::kNone));
  EXPECT_EQ(split[4].activations, std::vector<HeadActivation>(2, HeadActivation::kTanh));
  const auto merge = head_module_shapes(HeadVariant::kMerge, 1);
  ASSERT_EQ(merge.size(), 3u);
  EXPECT_EQ(merge[1].name, "reg_pred");
  EXPECT_EQ(merge[1].out_channels, 8);
  EXPECT_EQ(merge[1].activations[1], HeadActivation::kSigmoid);
  EXPECT_EQ(merge[1].activations[5], HeadActivation::kNone);
  EXPECT_EQ(merge[1].activations[6], HeadActivation::kTanh);
}

TEST(Head, ParamsFromTopologyModule) {
  const HeadModule reg{"reg_pred", 3, {Activation::kSigmoid, Activation::kNone, Activation::kTanh}};
  const auto p = head_module_params(reg, 64, 32);
  EXPECT_EQ(p.name, "reg_pred");
  EXPECT_EQ(p.in_channels, 64);
  EXPECT_EQ(p.hidden_channels, 32);
  EXPECT_EQ(p.out_channels, 3);
  EXPECT_EQ(p.activations, reg.activation);
  EXPECT_THROW(head_module_params(HeadModule{"x", 2, {Activation::kNone}}, 8, 8),
               std::invalid_argument);
}

// Hidden width 20 is not a multiple of 8: each module's slice of the wide conv is padded to a
// whole block, which the 1x1 must skip.
TEST(Head, SplitC1AndC3) {
  check_head(HeadVariant::kSplit, 1, 12, 20, 9, 13, 1);
  check_head(HeadVariant::kSplit, 3, 12, 20, 7, 5, 2);
}

TEST(Head, MergeC1AndC3) {
  check_head(HeadVariant::kMerge, 1, 12, 20, 9, 13, 3);
  check_head(HeadVariant::kMerge, 3, 12, 20, 5, 11, 4);
}

TEST(Head, CentredOffsets) {
  check_head(HeadVariant::kSplit, 1, 12, 20, 9, 13, 6, true);
  check_head(HeadVariant::kMerge, 3, 12, 20, 7, 5, 7, true);
}

TEST(Head, FullWidthChannels) {  // 128 -> 128 hidden, as in the checkpoint, at a small size
  check_head(HeadVariant::kMerge, 3, 128, 128, 6, 9, 5);
}

// Row strips (host/ops/head.h) give exactly the whole-map run's outputs, for the direct conv
// and every Winograd tile, odd heights and strips of one tile.
TEST(Head, RowStripsAreBitIdenticalToOneWholeMapRun) {
  auto& context = test::context();
  std::mt19937 rng(21);
  const int in = 16, hidden = 16, width = 9;
  const auto modules = random_modules(HeadVariant::kSplit, 3, in, hidden, rng);
  for (const int tile : {0, 2, 4, 6}) {  // 0: direct
    Conv2dTunables tunables = default_conv2d_tunables(context.device());
    tunables.algorithm = tile == 0 ? Conv2dAlgorithm::kDirect : Conv2dAlgorithm::kWinograd;
    if (tile != 0) tunables.winograd_tile = tile;
    for (const int height : {23, 16}) {
      const FeatureMapShape in_shape{in, height, width};
      const auto planar = test::random_vector(static_cast<size_t>(in) * height * width, rng);
      rt::Buffer<float> input(context, in_shape.padded_size());
      input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
      const auto outputs = [&](int max_strip_rows) {
        rt::BufferArena arena;
        Head head(context, modules, height, width, arena, tunables, max_strip_rows);
        arena.allocate(context);
        head.run(input);
        std::vector<std::vector<float>> out;
        for (int m = 0; m < head.module_count(); ++m)
          out.push_back(head.output(m).read(context.queue()));
        return std::make_pair(head.strip_rows(), out);
      };
      const auto [whole_rows, whole] = outputs(height);
      EXPECT_EQ(whole_rows, height);
      for (const int max_rows : {1, 2, 5, 8}) {
        const auto [rows, strips] = outputs(max_rows);
        EXPECT_LT(rows, height);
        EXPECT_TRUE(strips == whole) << "height " << height << ", strips of " << rows
                                     << " rows, Winograd tile " << tile << " (0: direct)";
      }
    }
  }
}

// The 1x1s fused into the Winograd output transform (host/ops/head.h) give exactly the separate
// hidden-map pass's outputs: every tile, both variants (Merge's 8-channel reg_pred takes two
// work-items per tile), 64- and 128-channel modules, whole maps and row strips. Hidden channels
// whose modules straddle a GEMM chunk (20: three blocks each, the sixth module across blocks
// 15 | 16) fall back to the separate pass.
TEST(Head, FusedEpilogueIsBitIdenticalToTheSeparatePass) {
  auto& context = test::context();
  std::mt19937 rng(33);
  struct Case {
    HeadVariant variant;
    int classes, in, hidden, height, width, max_strip_rows;
    bool fused;
  };
  for (const Case c : {Case{HeadVariant::kSplit, 3, 16, 16, 23, 9, 0, true},
                       Case{HeadVariant::kSplit, 1, 24, 64, 17, 13, 6, true},
                       Case{HeadVariant::kMerge, 1, 16, 128, 11, 7, 0, true},
                       Case{HeadVariant::kMerge, 3, 8, 16, 29, 10, 8, true},
                       Case{HeadVariant::kSplit, 1, 8, 20, 9, 9, 0, false}}) {
    const auto modules = random_modules(c.variant, c.classes, c.in, c.hidden, rng);
    const FeatureMapShape in_shape{c.in, c.height, c.width};
    const auto planar = test::random_vector(static_cast<size_t>(c.in) * c.height * c.width, rng);
    rt::Buffer<float> input(context, in_shape.padded_size());
    input.write(context.queue(), std::span<const float>(planar_to_blocked(planar, in_shape)));
    for (const int tile : {2, 4, 6}) {
      Conv2dTunables tunables = default_conv2d_tunables(context.device());
      tunables.algorithm = Conv2dAlgorithm::kWinograd;
      tunables.winograd_tile = tile;
      const auto outputs = [&](bool fuse) {
        rt::BufferArena arena;
        Head head(context, modules, c.height, c.width, arena, tunables, c.max_strip_rows, fuse);
        EXPECT_EQ(head.fused_epilogue(), fuse && c.fused);
        arena.allocate(context);
        head.run(input);
        std::vector<std::vector<float>> out;
        for (int m = 0; m < head.module_count(); ++m)
          out.push_back(head.output(m).read(context.queue()));
        return out;
      };
      const auto separate = outputs(false), fused = outputs(true);
      EXPECT_TRUE(fused == separate) << "hidden " << c.hidden << ", " << c.height << "x" << c.width
                                     << ", Winograd tile " << tile;
    }
  }
  // The direct conv (the GPU default) has no output transform to fuse into.
  rt::BufferArena arena;
  Conv2dTunables direct = default_conv2d_tunables(context.device());
  direct.algorithm = Conv2dAlgorithm::kDirect;
  EXPECT_FALSE(
      Head(context, random_modules(HeadVariant::kSplit, 1, 8, 16, rng), 5, 5, arena, direct)
          .fused_epilogue());
}

// The epilogue's kernels go into the wide conv's program only where they can run: a module
// across two output chunks (the fallback above) builds none of them.
TEST(Head, EpilogueIsBuiltOnlyWhenEveryModuleFitsAChunk) {
  auto& context = test::context();
  std::mt19937 rng(35);
  Conv2dTunables tunables = default_conv2d_tunables(context.device());
  tunables.algorithm = Conv2dAlgorithm::kWinograd;
  Conv2dParams wide;
  wide.in_channels = 8;
  wide.out_channels = 256;
  wide.leaky_relu = true;
  wide.weight = test::random_vector(static_cast<size_t>(wide.out_channels) * 8 * 9, rng);
  wide.bias.assign(static_cast<size_t>(wide.out_channels), 0.0f);
  const Conv2d plain(context, wide, tunables);  // no epilogue asked for
  const int chunk = plain.winograd_chunk_blocks();
  ASSERT_LT(chunk, wide.out_channels / kChannelBlock);
  const auto builds_epilogue = [&](std::vector<std::pair<int, int>> modules) {
    Conv2dParams p = wide;
    p.head_epilogue_chunk = Head::kOutChunk;
    p.head_epilogue_modules = std::move(modules);
    return Conv2d(context, p, tunables).head_epilogue();
  };
  EXPECT_TRUE(builds_epilogue({{0, chunk}, {chunk, 1}}));
  EXPECT_FALSE(builds_epilogue({{0, chunk - 1}, {chunk - 1, 2}}));
  EXPECT_FALSE(plain.head_epilogue());
}

TEST(Head, RejectsBadParams) {
  std::mt19937 rng(9);
  auto modules = random_modules(HeadVariant::kMerge, 1, 8, 8, rng);
  rt::BufferArena arena;
  modules[1].out_bias.pop_back();
  EXPECT_THROW(Head(test::context(), modules, 4, 4, arena), std::invalid_argument);
  modules = random_modules(HeadVariant::kMerge, 1, 8, 8, rng);
  modules[2].in_channels = 16;
  EXPECT_THROW(Head(test::context(), modules, 4, 4, arena), std::invalid_argument);
  EXPECT_THROW(head_module_shapes(HeadVariant::kSplit, 0), std::invalid_argument);
  modules = random_modules(HeadVariant::kMerge, 1, 8, 8, rng);
  EXPECT_THROW(Head(test::context(), modules, 4, 4, arena, std::nullopt, -1),
               std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
