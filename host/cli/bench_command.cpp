// centernet3d bench: per-stage timing of the detector over repeated runs of one frame.
#include <algorithm>
#include <iomanip>
#include <iostream>
#include <map>

#include "host/cli/commands.h"
#include "host/cli/startup_report.h"
#include "host/network/detector.h"
#include "host/synth/scene.h"

namespace cn3d::cli {
namespace {

struct Summary {
  double median, min, max;
};

Summary summarize(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  const double median = n % 2 == 1 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
  return {median, values.front(), values.back()};
}

// Kernels by device time, largest first, as milliseconds per frame and share of the sum.
void print_kernel_profile(std::ostream& out, const std::map<std::string, rt::KernelTiming>& timings,
                          int frames) {
  std::vector<std::pair<std::string, rt::KernelTiming>> rows(timings.begin(), timings.end());
  std::sort(rows.begin(), rows.end(),
            [](const auto& a, const auto& b) { return a.second.total_ms > b.second.total_ms; });
  double sum = 0.0;
  for (const auto& row : rows) sum += row.second.total_ms;
  out << "\nkernel device time per frame (profiled launches, " << frames << " frames)\n"
      << std::left << std::setw(34) << "kernel" << std::right << std::setw(12) << "ms/frame"
      << std::setw(12) << "launches" << std::setw(9) << "share"
      << "\n";
  for (const auto& [name, t] : rows)
    out << std::left << std::setw(34) << name << std::right << std::setw(12) << t.total_ms / frames
        << std::setw(12) << t.count / static_cast<size_t>(frames) << std::setw(8)
        << 100.0 * t.total_ms / sum << "%\n";
  out << std::left << std::setw(34) << "sum" << std::right << std::setw(12) << sum / frames << "\n";
}

}  // namespace

int run_bench(const Args& args) {
  const int frames = static_cast<int>(args.get_int("frames", 10, 1, 100000));
  const int warmup = static_cast<int>(args.get_int("warmup", 2, 0, 1000));
  DetectorOptions options;
  options.device = args.get_or("device", "");
  options.program_cache_dir = program_cache_option(args);
  options.memory = memory_plan_option(args);
  options.profiling = args.has("profile");
  Detector detector(args.required("model"), options);
  const auto& config = detector.config();

  PointCloud cloud;
  std::string source;
  if (const auto points = args.get("points")) {
    cloud = read_point_file(*points, config.voxel.num_point_features);
    source = *points;
  } else {
    SceneOptions scene_options;
    scene_options.num_features = config.voxel.num_point_features;  // 5: a single sweep
    cloud = make_synthetic_scene(scene_options).points;
    source = "built-in synthetic scene, seed 0";
  }
  std::cout << "device: " << detector.device().summary() << "\n"
            << "model: " << config.name << "\npoints: " << source << " (" << cloud.size()
            << " points)\n";
  print_device_memory(std::cout, detector);

  for (int i = 0; i < warmup; ++i) detector.detect(cloud);
  if (options.profiling) detector.context().profiler().reset();  // the timed runs only
  std::map<std::string, std::vector<double>> per_stage;
  std::vector<double> totals;
  Detection last;
  for (int i = 0; i < frames; ++i) {
    last = detector.detect(cloud);
    for (const auto& stage : last.timing) per_stage[stage.stage].push_back(stage.ms);
    totals.push_back(last.total_ms());
    std::cerr << "\rframe " << i + 1 << "/" << frames << std::flush;
  }
  std::cerr << "\n";
  std::cout << "voxels: " << last.num_voxels << ", boxes: " << last.boxes.size() << "\n"
            << "frames: " << frames << " after " << warmup << " warm-up\n\n"
            << std::left << std::setw(18) << "stage" << std::right << std::setw(12) << "median ms"
            << std::setw(10) << "min" << std::setw(10) << "max"
            << "\n"
            << std::fixed << std::setprecision(2);
  for (const char* stage : Network::kStages) {
    const auto s = summarize(per_stage[stage]);
    std::cout << std::left << std::setw(18) << stage << std::right << std::setw(12) << s.median
              << std::setw(10) << s.min << std::setw(10) << s.max << "\n";
  }
  const auto total = summarize(totals);
  std::cout << std::left << std::setw(18) << "total" << std::right << std::setw(12) << total.median
            << std::setw(10) << total.min << std::setw(10) << total.max << "\n"
            << "frames per second (median): " << 1000.0 / total.median << "\n";
  if (options.profiling) print_kernel_profile(std::cout, detector.kernel_timings(), frames);
  return 0;
}

}  // namespace cn3d::cli
