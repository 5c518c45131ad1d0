// Host voxel assignment + device mean features against the plain reference (tests/reference).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "host/io/point_cloud.h"
#include "host/ops/voxel_features.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "tests/reference/voxelize.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/shared_data.h"

namespace cn3d {
namespace {

// OpenCL allows 2.5 ulp for single-precision division; the sums are done in the same order as
// the reference, so the division is the only possible difference.
constexpr test::Tolerance kMeanTolerance{0.0, 3.0e-7};

struct DeviceResult {
  VoxelSet voxels;
  std::vector<float> features;
  std::vector<int32_t> coords;
};

DeviceResult run_device(const PointCloud& cloud, const VoxelGridConfig& config) {
  auto& context = test::context();
  Voxelizer voxelizer(config);
  rt::BufferArena arena;
  VoxelFeatureEncoder encoder(context, config, arena);
  arena.allocate(context);
  DeviceResult result;
  voxelizer.voxelize(cloud, result.voxels);
  encoder.run(result.voxels);
  const size_t n = static_cast<size_t>(result.voxels.num_voxels);
  result.features = encoder.features().read(context.queue(), n * config.num_point_features);
  result.coords = encoder.coords().read(context.queue(), n * 4);
  return result;
}

void expect_matches_reference(const PointCloud& cloud, const VoxelGridConfig& config) {
  const ref::Voxels expected = ref::voxelize(cloud, config);
  const DeviceResult actual = run_device(cloud, config);
  const auto& stats = actual.voxels.stats;
  ASSERT_EQ(static_cast<size_t>(actual.voxels.num_voxels), expected.coords.size());
  EXPECT_EQ(stats.out_of_range, expected.out_of_range);
  EXPECT_EQ(stats.voxel_full, expected.voxel_full);
  EXPECT_EQ(stats.dropped_at_voxel_cap, expected.dropped_at_voxel_cap);

  std::vector<int32_t> expected_coords;
  std::vector<float> expected_features;
  size_t kept = 0;
  for (size_t v = 0; v < expected.coords.size(); ++v) {
    expected_coords.insert(expected_coords.end(), expected.coords[v].begin(),
                           expected.coords[v].end());
    expected_features.insert(expected_features.end(), expected.mean_features[v].begin(),
                             expected.mean_features[v].end());
    EXPECT_EQ(actual.voxels.counts[v], static_cast<int32_t>(expected.point_indices[v].size()))
        << "voxel " << v;
    kept += expected.point_indices[v].size();
  }
  EXPECT_EQ(stats.points_kept, kept);
  EXPECT_EQ(stats.points_in,
            stats.points_kept + stats.out_of_range + stats.voxel_full + stats.dropped_at_voxel_cap);
  EXPECT_EQ(actual.coords, expected_coords) << "voxel coordinates or order differ";
  EXPECT_TRUE(test::all_near(actual.features, expected_features, kMeanTolerance));
}

// A 32 x 32 x 4 grid with odd voxel sizes per axis.
VoxelGridConfig small_config(int max_voxels = 500, int max_points = 3) {
  VoxelGridConfig config;
  config.point_range = {0.0f, -4.0f, -1.0f, 6.4f, 4.0f, 1.0f};
  config.voxel_size = {0.2f, 0.25f, 0.5f};
  config.max_voxels = max_voxels;
  config.max_points_per_voxel = max_points;
  return config;
}

// Random points over a box 10% larger than the range (so some are out of range), with a share
// exactly on voxel borders and on the range limits, and repeats of earlier points.
PointCloud random_cloud(const VoxelGridConfig& config, size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::vector<float> values;
  for (size_t i = 0; i < n; ++i) {
    const float kind = unit(rng);
    float p[4];
    if (kind < 0.1f && i > 0) {  // duplicate of an earlier point
      const size_t j = static_cast<size_t>(unit(rng) * static_cast<float>(i)) % i;
      std::copy_n(values.begin() + static_cast<long>(j * 4), 4, p);
    } else {
      for (int a = 0; a < 3; ++a) {
        const float lo = config.point_range[a], hi = config.point_range[a + 3];
        const float span = hi - lo;
        if (kind < 0.3f) {  // on a voxel border, including the range limits themselves
          const int k = static_cast<int>(unit(rng) * (span / config.voxel_size[a] + 1.0f));
          p[a] = lo + static_cast<float>(k) * config.voxel_size[a];
        } else {
          p[a] = lo - 0.05f * span + unit(rng) * 1.1f * span;
        }
      }
      p[3] = unit(rng);
    }
    values.insert(values.end(), p, p + 4);
  }
  PointCloud cloud;
  cloud.num_features = 4;
  cloud.values = std::move(values);
  return cloud;
}

TEST(Voxelize, RandomCloudsMatchReference) {
  for (unsigned seed = 1; seed <= 5; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const auto config = small_config();
    expect_matches_reference(random_cloud(config, 1237 * seed, seed), config);
  }
}

TEST(Voxelize, MoreVoxelsThanTheCapStopsReading) {
  const auto config = small_config(/*max_voxels=*/37, /*max_points=*/2);
  const PointCloud cloud = random_cloud(config, 3001, 7);
  expect_matches_reference(cloud, config);
  VoxelSet voxels;
  Voxelizer(config).voxelize(cloud, voxels);
  EXPECT_EQ(voxels.num_voxels, 37);
  EXPECT_GT(voxels.stats.dropped_at_voxel_cap, 0u);
}

TEST(Voxelize, NonFinitePointsAreOutOfRangeWhenGivenDirectly) {
  const auto config = small_config();
  PointCloud cloud = random_cloud(config, 400, 3);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  cloud.values[0] = nan;
  cloud.values[5] = inf;
  cloud.values[10] = -inf;
  cloud.values[40] = 1e30f;
  expect_matches_reference(cloud, config);
  VoxelSet voxels;
  Voxelizer(config).voxelize(cloud, voxels);
  EXPECT_GE(voxels.stats.out_of_range, 4u);
}

TEST(Voxelize, MakePointCloudDropsAndCountsNonFinite) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> values = {1, 2, 3, 4, nan, 0, 0, 0, 5, 6, 7, 8, 0, 0, HUGE_VALF, 1};
  const PointCloud cloud = make_point_cloud(values, 4);
  EXPECT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.non_finite_dropped, 2u);
  EXPECT_EQ(cloud.values, (std::vector<float>{1, 2, 3, 4, 5, 6, 7, 8}));
}

TEST(Voxelize, EmptyCloudGivesNoVoxels) {
  const auto config = small_config();
  PointCloud cloud;
  const DeviceResult result = run_device(cloud, config);
  EXPECT_EQ(result.voxels.num_voxels, 0);
  EXPECT_EQ(result.voxels.stats.points_in, 0u);
}

TEST(Voxelize, SinglePointOnTheUpperBorderIsOutOfRange) {
  const auto config = small_config();
  const PointCloud cloud = make_point_cloud(std::vector<float>{6.4f, 0.0f, 0.0f, 1.0f}, 4);
  VoxelSet voxels;
  Voxelizer(config).voxelize(cloud, voxels);
  EXPECT_EQ(voxels.num_voxels, 0);
  EXPECT_EQ(voxels.stats.out_of_range, 1u);
}

TEST(Voxelize, FivePointFeatures) {
  auto config = small_config();
  config.num_point_features = 5;
  PointCloud four = random_cloud(config, 800, 11);
  PointCloud cloud;
  cloud.num_features = 5;
  for (size_t i = 0; i < four.size(); ++i) {
    const auto p = four.point(i);
    cloud.values.insert(cloud.values.end(), p.begin(), p.end());
    cloud.values.push_back(0.05f * static_cast<float>(i % 10));  // a time lag
  }
  expect_matches_reference(cloud, config);
}

TEST(Voxelize, ReusedVoxelizerGivesTheSameResultEveryFrame) {
  const auto config = small_config();
  const PointCloud a = random_cloud(config, 900, 21), b = random_cloud(config, 300, 22);
  Voxelizer voxelizer(config);
  VoxelSet first, again;
  voxelizer.voxelize(a, first);
  voxelizer.voxelize(b, again);
  voxelizer.voxelize(a, again);
  EXPECT_EQ(first.num_voxels, again.num_voxels);
  EXPECT_EQ(first.coords, again.coords);
  EXPECT_EQ(first.counts, again.counts);
  EXPECT_EQ(first.points, again.points);  // slots past a count are zero again, not stale
}

TEST(Voxelize, MismatchedFeatureCountIsAnError) {
  const auto config = small_config();
  PointCloud cloud;
  cloud.num_features = 5;
  VoxelSet voxels;
  EXPECT_THROW(Voxelizer(config).voxelize(cloud, voxels), std::invalid_argument);
}

TEST(Voxelize, RealKittiFramesMatchReference) {
  CN3D_REQUIRE_KITTI();
  const VoxelGridConfig config;  // KITTI Car config
  for (const auto& id : test::kitti_frames()) {
    SCOPED_TRACE("frame " + id);
    const PointCloud reduced =
        read_point_file(test::kitti_dir() / "velodyne_reduced" / (id + ".bin"));
    expect_matches_reference(reduced, config);
  }
}

TEST(Voxelize, RealFullScanMatchesReference) {
  CN3D_REQUIRE_KITTI();
  const VoxelGridConfig config;
  const auto id = test::kitti_frames().front();
  const PointCloud full = read_point_file(test::kitti_dir() / "velodyne" / (id + ".bin"));
  expect_matches_reference(full, config);
}

}  // namespace
}  // namespace cn3d
