// Voxelization of the real KITTI frames (reduced and full scans) and of the legacy synthetic scene:
// host assignment and the device feature kernel timed separately.
#include <benchmark/benchmark.h>

#include <chrono>
#include <filesystem>
#include <iostream>

#include "host/io/point_cloud.h"
#include "host/ops/voxel_features.h"
#include "host/synth/scene.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace {

std::filesystem::path kitti_dir() {
  if (const char* env = std::getenv("CN3D_SHARED_DIR"))
    return std::filesystem::path(env) / "data/kitti/training";
  return std::filesystem::path(CN3D_DEFAULT_SHARED_DIR) / "data/kitti/training";
}

cn3d::rt::Context& context() {
  static cn3d::rt::Context instance(
      cn3d::rt::select_device(cn3d::rt::list_devices(), cn3d::rt::device_selector("")),
      cn3d::rt::Context::Options{.profiling = true, .extra_build_options = {}});
  return instance;
}

void bench_host_assignment(benchmark::State& state, cn3d::PointCloud cloud) {
  const cn3d::VoxelGridConfig config;
  cn3d::Voxelizer voxelizer(config);
  cn3d::VoxelSet voxels;
  voxelizer.voxelize(cloud, voxels);  // sizes the output once
  for (auto _ : state) {
    voxelizer.voxelize(cloud, voxels);
    benchmark::DoNotOptimize(voxels.num_voxels);
  }
  state.counters["points"] = static_cast<double>(cloud.size());
  state.counters["voxels"] = voxels.num_voxels;
}

// Upload of the voxel tensor plus the mean kernel; the kernel alone is reported from its
// profiling events as kernel_ms.
void bench_device_features(benchmark::State& state, cn3d::PointCloud cloud) {
  const cn3d::VoxelGridConfig config;
  auto& ctx = context();
  cn3d::Voxelizer voxelizer(config);
  cn3d::VoxelSet voxels;
  voxelizer.voxelize(cloud, voxels);
  cn3d::rt::BufferArena arena;
  cn3d::VoxelFeatureEncoder encoder(ctx, config, arena);
  arena.allocate(ctx);
  encoder.run(voxels);
  ctx.finish();
  ctx.profiler().reset();
  for (auto _ : state) {
    encoder.run(voxels);
    ctx.finish();
  }
  const auto& timings = ctx.profiler().collect();
  const auto it = timings.find("voxel_mean_features");
  if (it != timings.end() && it->second.count > 0)
    state.counters["kernel_ms"] = it->second.total_ms / static_cast<double>(it->second.count);
  state.counters["voxels"] = voxels.num_voxels;
  ctx.profiler().reset();
}

void register_frame(const std::string& label, const cn3d::PointCloud& cloud) {
  benchmark::RegisterBenchmark(("voxelize_host/" + label).c_str(), bench_host_assignment, cloud)
      ->Unit(benchmark::kMillisecond);
  benchmark::RegisterBenchmark(("voxelize_device/" + label).c_str(), bench_device_features, cloud)
      ->Unit(benchmark::kMillisecond);
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  std::cout << "device: " << context().device().summary() << std::endl;
  // The legacy scene (a 360-degree cloud of ~100k points): docs/benchmarks.md's row is of it.
  register_frame("synthetic_seed0",
                 cn3d::make_synthetic_scene({.style = cn3d::SceneStyle::kLegacy}).points);
  const auto dir = kitti_dir();
  if (std::filesystem::is_directory(dir / "velodyne_reduced")) {
    for (const char* id : {"000000", "000001", "000002", "000003", "000004", "000005"}) {
      const auto reduced = dir / "velodyne_reduced" / (std::string(id) + ".bin");
      const auto full = dir / "velodyne" / (std::string(id) + ".bin");
      if (std::filesystem::exists(reduced))
        register_frame(std::string("reduced_") + id, cn3d::read_point_file(reduced));
      if (std::filesystem::exists(full))
        register_frame(std::string("full_") + id, cn3d::read_point_file(full));
    }
  } else {
    std::cerr << "KITTI frames not found under " << dir
              << "; benchmarking the synthetic scene only\n";
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
