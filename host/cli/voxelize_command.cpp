#include <algorithm>
#include <chrono>
#include <iomanip>
#include <iostream>

#include "host/cli/commands.h"
#include "host/ops/voxel_features.h"
#include "host/synth/scene.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"

namespace cn3d::cli {

int run_voxelize(const Args& args) {
  const auto devices = rt::list_devices();
  rt::Context context(
      rt::select_device(devices, rt::device_selector(args.get_or("device", ""))),
      rt::Context::Options{.profiling = args.has("profile"), .extra_build_options = {}});
  std::cout << "device: " << context.device().summary() << "\n";

  PointCloud cloud;
  if (const auto path = args.get("points")) {
    cloud = read_point_file(*path);
    std::cout << "points: " << *path << "\n";
  } else {
    SceneOptions options;
    options.seed = static_cast<uint64_t>(args.get_int("seed", 0, 0, INT64_MAX));
    cloud = make_synthetic_scene(options).points;
    std::cout << "points: built-in synthetic scene, seed " << options.seed << "\n";
  }

  const VoxelGridConfig config;  // the KITTI Car config of the training code (spec §1)
  Voxelizer voxelizer(config);
  rt::BufferArena arena;
  VoxelFeatureEncoder encoder(context, config, arena);
  arena.allocate(context);

  VoxelSet voxels;
  const auto t0 = std::chrono::steady_clock::now();
  voxelizer.voxelize(cloud, voxels);
  const auto t1 = std::chrono::steady_clock::now();
  encoder.run(voxels);
  context.finish();
  const auto t2 = std::chrono::steady_clock::now();

  const auto ms = [](auto a, auto b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
  };
  const auto& s = voxels.stats;
  std::cout << "read " << s.points_in << " points (" << cloud.non_finite_dropped
            << " non-finite dropped on load)\n"
            << "kept " << s.points_kept << ", out of range " << s.out_of_range << ", over "
            << config.max_points_per_voxel << " per voxel " << s.voxel_full << ", dropped at the "
            << config.max_voxels << "-voxel cap " << s.dropped_at_voxel_cap << "\n"
            << "voxels: " << voxels.num_voxels << "\n";
  if (s.dropped_at_voxel_cap > 0)
    std::cerr << "warning: voxel cap reached; " << s.dropped_at_voxel_cap << " points dropped\n";

  const auto features =
      encoder.features().read(context.queue(), static_cast<size_t>(voxels.num_voxels) * 4);
  double mean[4] = {0, 0, 0, 0};
  for (size_t i = 0; i < features.size(); ++i) mean[i % 4] += features[i];
  const double n = std::max(voxels.num_voxels, 1);
  std::cout << std::fixed << std::setprecision(3) << "mean voxel feature: x " << mean[0] / n
            << ", y " << mean[1] / n << ", z " << mean[2] / n << ", reflectance " << mean[3] / n
            << "\n";
  int histogram[6] = {0, 0, 0, 0, 0, 0};
  for (int v = 0; v < voxels.num_voxels; ++v) ++histogram[std::min(voxels.counts[v], 5)];
  std::cout << "points per voxel: 1:" << histogram[1] << " 2:" << histogram[2]
            << " 3:" << histogram[3] << " 4:" << histogram[4] << " 5:" << histogram[5] << "\n";
  std::cout << "time: host assignment " << ms(t0, t1) << " ms, upload + device features "
            << ms(t1, t2) << " ms\n";
  if (context.profiling())
    for (const auto& [name, t] : context.profiler().collect())
      std::cout << "kernel " << name << ": " << t.count << "x, total " << t.total_ms << " ms\n";
  return 0;
}

}  // namespace cn3d::cli
