// The whole 14-layer sparse encoder (host/sparse/sparse_encoder) on the voxels of real KITTI
// frames, with seeded random weights and BatchNorm statistics, against the plain reference
// (tests/reference/sparse_conv) layer by layer, then the BEV map against the reference densify.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <random>
#include <set>

#include "host/io/point_cloud.h"
#include "host/ops/voxel_features.h"
#include "host/sparse/sparse_encoder.h"
#include "host/sparse/sparse_encoder_model.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "tests/reference/sparse_conv.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/models_dir.h"
#include "tests/support/shared_data.h"

namespace cn3d {
namespace {

// Each layer's reference is fed the device's own input of that layer, so errors do not
// compound: the tolerance is that of one layer, float FMA sums of up to 27 * 64 products vs
// double sums. The products' magnitudes add up to ~30x the layer's output rms, so float
// rounding (6e-8 per add) can leave a few 1e-5 * rms where the sum cancels: |a - e| <=
// 1e-4 * rms(e) + 1e-4 * |e| (worst seen over the six frames: 5e-5 at rms 0.85).
constexpr double kAbsPerRms = 1e-4;
constexpr double kRel = 1e-4;

// The strided output set computed independently of the rulebook: every output whose window
// covers an input, in key order.
std::vector<int32_t> expected_strided_sites(const sparse::SiteSet& in,
                                            const sparse::ConvGeometry& g) {
  const sparse::SparseGrid og = g.output_grid(in.grid);
  const int extent[3] = {og.depth, og.height, og.width};
  std::set<std::array<int32_t, 4>> out;
  for (int i = 0; i < in.size(); ++i) {
    const int32_t* c = &in.coords[static_cast<size_t>(i) * 4];
    std::vector<int> cand[3];
    for (int a = 0; a < 3; ++a)
      for (int o = 0; o < extent[a]; ++o) {
        const int lo = o * g.stride[a] - g.padding[a];
        if (c[a + 1] >= lo && c[a + 1] < lo + g.kernel[a]) cand[a].push_back(o);
        if (lo > c[a + 1]) break;
      }
    for (int z : cand[0])
      for (int y : cand[1])
        for (int x : cand[2]) out.insert({c[0], z, y, x});
  }
  std::vector<int32_t> coords;
  for (const auto& c : out) coords.insert(coords.end(), c.begin(), c.end());
  return coords;
}

void run_frame(const std::string& id) {
  auto& context = test::context();
  const VoxelGridConfig config;
  const PointCloud cloud = read_point_file(test::kitti_dir() / "velodyne_reduced" / (id + ".bin"));
  Voxelizer voxelizer(config);
  VoxelSet voxels;
  voxelizer.voxelize(cloud, voxels);

  const auto layers = kitti_sparse_encoder_layers();
  const auto weights = random_sparse_encoder_weights(layers, 1234);
  rt::BufferArena arena;
  VoxelFeatureEncoder vfe(context, config, arena);
  SparseEncoder encoder(context, config, layers, weights, arena);
  arena.allocate(context);
  vfe.run(voxels);

  std::vector<std::vector<float>> outputs(layers.size());
  encoder.run(voxels, vfe.features(), [&](size_t l, const rt::Buffer<float>& out, int n) {
    context.finish();
    outputs[l] = out.read(context.queue(), static_cast<size_t>(n) *
                                               static_cast<size_t>(encoder.conv(l).out_stride()));
  });
  context.finish();
  const auto voxel_features = vfe.features().read(
      context.queue(), static_cast<size_t>(voxels.num_voxels) * config.num_point_features);

  std::cout << "[ frame " << id << " ] " << cloud.size() << " points, sites per stage:";
  for (int s = 0; s < encoder.num_stages(); ++s) std::cout << " " << encoder.sites(s).size();
  std::cout << "\n[ frame " << id << " ] pairs per rulebook:";
  for (const auto& key : encoder.rulebook_keys())
    std::cout << " " << key << "=" << encoder.rulebook(key).pairs;
  std::cout << std::endl;
  EXPECT_EQ(encoder.sites(0).size(), voxels.num_voxels);
  ASSERT_EQ(encoder.num_stages(), 5);

  for (size_t l = 0; l < layers.size(); ++l) {
    SCOPED_TRACE("layer " + std::to_string(l + 1) + " " + layers[l].name);
    const auto& spec = layers[l];
    const sparse::SiteSet& in_sites = encoder.sites(encoder.input_stage(l));
    const sparse::SiteSet& out_sites = encoder.sites(encoder.output_stage(l));
    if (!spec.submanifold) {
      EXPECT_EQ(out_sites.coords, expected_strided_sites(in_sites, spec.geometry()));
    }
    const std::vector<float>& input = l == 0 ? voxel_features : outputs[l - 1];
    const int in_stride = l == 0 ? config.num_point_features : encoder.conv(l - 1).out_stride();
    const auto expected =
        ref::sparse_conv(in_sites, input, in_stride, spec.in_channels, out_sites, spec.geometry(),
                         spec.submanifold, weights[l].weight, spec.out_channels, weights[l].bn);
    const size_t stride = static_cast<size_t>(encoder.conv(l).out_stride());
    const size_t cout = static_cast<size_t>(spec.out_channels);
    const size_t n = static_cast<size_t>(out_sites.size());
    ASSERT_EQ(outputs[l].size(), n * stride);
    std::vector<float> actual(n * cout);
    for (size_t o = 0; o < n; ++o)
      for (size_t c = 0; c < cout; ++c) actual[o * cout + c] = outputs[l][o * stride + c];
    double sum2 = 0.0;
    for (float v : expected) sum2 += static_cast<double>(v) * v;
    const double rms = std::sqrt(sum2 / static_cast<double>(std::max<size_t>(1, expected.size())));
    EXPECT_GT(rms, 1e-3) << "activations vanished: the test would prove little";
    EXPECT_LT(rms, 1e3) << "activations exploded";
    double worst = 0.0;
    for (size_t i = 0; i < actual.size(); ++i)
      worst = std::max(worst, std::abs(static_cast<double>(actual[i]) - expected[i]));
    std::cout << "[ frame " << id << " ] layer " << l + 1 << " " << spec.name << ": " << n
              << " sites, rms " << rms << ", max |device - reference| " << worst << "\n";
    EXPECT_TRUE(test::all_near(actual, expected, {kAbsPerRms * rms, kRel}));
  }

  // BEV: an exact copy of the last layer's values, zeros elsewhere.
  const FeatureMapShape& shape = encoder.bev_shape();
  EXPECT_EQ(shape.channels, 128);
  EXPECT_EQ(shape.height, 200);
  EXPECT_EQ(shape.width, 176);
  const auto bev = encoder.bev().read(context.queue());
  const auto expected_bev = ref::sparse_to_bev(encoder.sites(4), outputs.back(),
                                               encoder.conv(layers.size() - 1).out_stride(), 64);
  EXPECT_EQ(blocked_to_planar(bev, shape), expected_bev);

  // Same frame again: bit-identical, and no device allocation in the steady state.
  const size_t allocations = context.allocation_count();
  encoder.run(voxels, vfe.features());
  context.finish();
  EXPECT_EQ(context.allocation_count(), allocations);
  EXPECT_EQ(encoder.bev().read(context.queue()), bev) << "not deterministic";
}

TEST(SparseEncoder, RealKittiFrameMatchesReferenceLayerByLayer) {
  CN3D_REQUIRE_KITTI();
  // One frame by default (CI has 2 cores); CN3D_SPARSE_ALL_FRAMES=1 runs every frame present.
  const auto frames = test::kitti_frames();
  const bool all = std::getenv("CN3D_SPARSE_ALL_FRAMES") != nullptr;
  for (size_t i = 0; i < (all ? frames.size() : 1); ++i) {
    SCOPED_TRACE("frame " + frames[i]);
    run_frame(frames[i]);
  }
}

TEST(SparseEncoder, KittiLayerListFollowsTheSpec) {
  const auto layers = kitti_sparse_encoder_layers();
  ASSERT_EQ(layers.size(), 14u);
  EXPECT_EQ(layers[0].name, "middle_encoder.conv0.0");
  EXPECT_EQ(layers[0].bn_prefix, "middle_encoder.conv0.1");
  EXPECT_EQ(layers[1].name, "middle_encoder.conv0.3");
  EXPECT_EQ(layers[2].name, "middle_encoder.down0.0");
  EXPECT_FALSE(layers[2].submanifold);
  EXPECT_EQ(layers[8].name, "middle_encoder.conv2.6");
  EXPECT_EQ(layers[8].bn_prefix, "middle_encoder.conv2.7");
  EXPECT_EQ(layers[13].name, "middle_encoder.down3.0");
  EXPECT_EQ(layers[13].kernel, (std::array<int, 3>{3, 1, 1}));
  EXPECT_EQ(layers[13].stride, (std::array<int, 3>{2, 1, 1}));
  EXPECT_EQ(layers[13].padding, (std::array<int, 3>{0, 0, 0}));
  const int cin[] = {4, 16, 16, 32, 32, 32, 64, 64, 64, 64, 64, 64, 64, 64};
  const int cout[] = {16, 16, 32, 32, 32, 64, 64, 64, 64, 64, 64, 64, 64, 64};
  const char* keys[] = {"subm0", "subm0", "down0", "subm1", "subm1", "down1", "subm2",
                        "subm2", "subm2", "down2", "subm3", "subm3", "subm3", "down3"};
  for (size_t l = 0; l < 14; ++l) {
    EXPECT_EQ(layers[l].in_channels, cin[l]) << l;
    EXPECT_EQ(layers[l].out_channels, cout[l]) << l;
    EXPECT_EQ(layers[l].rulebook, keys[l]) << l;
  }
}

// The model's topology gives the same 14 layers; its weights come out in layer order, and an
// encoder built from them runs on a real frame.
TEST(SparseEncoder, LayersAndWeightsFromAModel) {
  const ModelConfig config = load_model_config(test::models_dir() / "kitti-car-code.json");
  const Model model(config, random_model_weights(config, 5));
  const auto layers = sparse_encoder_layers(model);
  const auto expected = kitti_sparse_encoder_layers();
  ASSERT_EQ(layers.size(), expected.size());
  for (size_t l = 0; l < layers.size(); ++l) {
    EXPECT_EQ(layers[l].name, expected[l].name);
    EXPECT_EQ(layers[l].bn_prefix, expected[l].bn_prefix);
    EXPECT_EQ(layers[l].submanifold, expected[l].submanifold);
    EXPECT_EQ(layers[l].in_channels, expected[l].in_channels);
    EXPECT_EQ(layers[l].out_channels, expected[l].out_channels);
    EXPECT_EQ(layers[l].kernel, expected[l].kernel);
    EXPECT_EQ(layers[l].stride, expected[l].stride);
    EXPECT_EQ(layers[l].padding, expected[l].padding);
    EXPECT_EQ(layers[l].rulebook, expected[l].rulebook);
    EXPECT_FLOAT_EQ(layers[l].leaky_slope, config.network.leaky_relu_slope);
  }
  const auto weights = sparse_encoder_weights(model);
  ASSERT_EQ(weights.size(), layers.size());
  EXPECT_EQ(weights[0].weight.size(), 27u * 4 * 16);
  EXPECT_EQ(weights[13].weight.size(), 3u * 64 * 64);
  EXPECT_EQ(weights[13].bn.weight.size(), 64u);
  EXPECT_FLOAT_EQ(weights[13].bn.eps, 1e-3f);

  CN3D_REQUIRE_KITTI();
  auto& context = test::context();
  Voxelizer voxelizer(config.voxel);
  VoxelSet voxels;
  voxelizer.voxelize(
      read_point_file(test::kitti_dir() / "velodyne_reduced" / (test::kitti_frames()[0] + ".bin")),
      voxels);
  rt::BufferArena arena;
  VoxelFeatureEncoder vfe(context, config.voxel, arena);
  SparseEncoder encoder(context, config.voxel, layers, weights, arena);
  arena.allocate(context);
  vfe.run(voxels);
  encoder.run(voxels, vfe.features());
  context.finish();
  const auto bev = encoder.bev().read(context.queue());
  const size_t nonzero =
      static_cast<size_t>(std::count_if(bev.begin(), bev.end(), [](float v) { return v != 0.0f; }));
  EXPECT_GT(nonzero, 0u);
  EXPECT_TRUE(std::all_of(bev.begin(), bev.end(), [](float v) { return std::isfinite(v); }));
}

TEST(SparseEncoder, PlansStagesFromTheGridAndRefusesOverflow) {
  auto& context = test::context();
  VoxelGridConfig config;
  config.max_voxels = 64;
  const auto layers = kitti_sparse_encoder_layers();
  const auto weights = random_sparse_encoder_weights(layers, 7);
  rt::BufferArena arena;
  VoxelFeatureEncoder vfe(context, config, arena);
  SparseEncoder encoder(context, config, layers, weights, arena, {.max_sites = 70});
  arena.allocate(context);
  EXPECT_EQ(encoder.stage_grid(1), (sparse::SparseGrid{1, 20, 800, 704}));
  EXPECT_EQ(encoder.stage_grid(4), (sparse::SparseGrid{1, 2, 200, 176}));
  EXPECT_EQ(encoder.site_capacity(0), 64);
  EXPECT_EQ(encoder.site_capacity(1), 70);
  // 64 isolated voxels at odd coordinates: each feeds 8 outputs of down0, 512 > 70.
  VoxelSet voxels;
  voxels.num_voxels = 64;
  voxels.max_points_per_voxel = config.max_points_per_voxel;
  voxels.num_point_features = 4;
  voxels.points.assign(static_cast<size_t>(64 * config.max_points_per_voxel * 4), 1.0f);
  voxels.counts.assign(64, 1);
  for (int i = 0; i < 64; ++i) voxels.coords.insert(voxels.coords.end(), {0, 1, 9 + 10 * i, 7});
  vfe.run(voxels);
  EXPECT_THROW(encoder.run(voxels, vfe.features()), std::runtime_error);
  // An empty frame gives an all-zero BEV map.
  voxels.num_voxels = 0;
  vfe.run(voxels);
  encoder.run(voxels, vfe.features());
  context.finish();
  const auto bev = encoder.bev().read(context.queue());
  EXPECT_TRUE(std::all_of(bev.begin(), bev.end(), [](float v) { return v == 0.0f; }));
}

}  // namespace
}  // namespace cn3d
