// centernet3d soak: many frames through one Detector, checking what a long-running vehicle
// process needs: resident memory and device buffers flat after warm-up, and every input giving
// bit-identical results every time it comes round. Prints a combined digest of the results so
// two processes (or two machines with the same device) can be compared.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>

#include "host/cli/commands.h"
#include "host/cli/progress.h"
#include "host/io/frame_list.h"
#include "host/network/detection_digest.h"
#include "host/network/detector.h"
#include "host/synth/scene.h"
#include "host/util/process_memory.h"

namespace cn3d::cli {
namespace {

// One input of the rotation: a real file (read from disk every time it comes round, so the
// reader is soaked too) or a synthetic scene generated once.
struct SoakInput {
  std::string name;
  std::filesystem::path file;  // empty for synthetic scenes
  PointCloud cloud;
  std::optional<uint64_t> digest;  // of the first result
};

// Synthetic street scans (360 degrees) of three densities (≈ 104k, 26k and 7k points), and an
// empty cloud.
std::vector<SoakInput> synthetic_inputs(int num_features) {
  struct Variant {
    const char* name;
    uint64_t seed;
    int beams;
    float azimuth_step_deg;
  };
  const Variant variants[] = {{"synth-64-beams", 11, 64, 0.2f},
                              {"synth-32-beams", 12, 32, 0.4f},
                              {"synth-16-beams", 13, 16, 0.8f}};
  std::vector<SoakInput> inputs;
  for (const Variant& variant : variants) {
    SceneOptions options;
    options.seed = variant.seed;
    options.beams = variant.beams;
    options.azimuth_step_deg = variant.azimuth_step_deg;
    options.camera_view = false;  // full 360-degree scans, the largest clouds
    options.objects_ahead = false;
    options.num_features = num_features;  // 5: a single sweep (time lag 0)
    PointCloud points = make_synthetic_scene(options).points;
    inputs.push_back({variant.name, {}, std::move(points), {}});
  }
  PointCloud empty;
  empty.num_features = num_features;
  inputs.push_back({"empty", {}, std::move(empty), {}});
  return inputs;
}

double megabytes(size_t bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

}  // namespace

int run_soak(const Args& args) {
  const size_t iterations = static_cast<size_t>(args.get_int("iterations", 1000, 1, 100'000'000));
  DetectorOptions options;
  options.device = args.get_or("device", "");
  Detector detector(args.required("model"), options);
  const int features = detector.config().voxel.num_point_features;

  // Real and synthetic inputs alternate, so consecutive frames differ in size.
  std::vector<SoakInput> real, synthetic = synthetic_inputs(features);
  if (const auto points = args.get("points"))
    for (const auto& file : list_point_files(*points))
      real.push_back({file.stem().string(), file, {}, {}});
  std::vector<SoakInput> inputs;
  for (size_t i = 0; i < std::max(real.size(), synthetic.size()); ++i) {
    if (i < real.size()) inputs.push_back(std::move(real[i]));
    if (i < synthetic.size()) inputs.push_back(std::move(synthetic[i]));
  }
  // Warm-up: every input twice by default, so allocator pools reach their working size.
  const size_t warmup = static_cast<size_t>(
      args.get_int("warmup", static_cast<long long>(2 * inputs.size()), 0, 100'000'000));
  const double max_growth_mb =
      static_cast<double>(args.get_int("max-rss-growth-mb", 32, 0, 1 << 20));

  std::ofstream log;
  if (const auto path = args.get("log")) {
    log.open(*path);
    if (!log) throw std::runtime_error("cannot write " + *path);
    log << "frame,input,points,voxels,boxes,ms,rss_bytes,device_allocations,device_bytes,digest\n";
  }
  std::cout << "device: " << detector.device().summary() << "\nmodel: " << detector.config().name
            << "\ninputs: " << inputs.size() << " (" << inputs.size() - synthetic.size()
            << " files, 3 synthetic scenes, 1 empty cloud), in rotation\nframes: " << iterations
            << " after " << warmup << " warm-up\n";

  size_t mismatches = 0, baseline_rss = 0, max_rss = 0, baseline_allocations = 0,
         baseline_bytes = 0;
  double total_ms = 0.0;
  Progress progress("soak", warmup + iterations);
  for (size_t frame = 0; frame < warmup + iterations; ++frame) {
    SoakInput& input = inputs[frame % inputs.size()];
    const PointCloud cloud =
        input.file.empty() ? input.cloud : read_point_file(input.file, features);
    const auto start = std::chrono::steady_clock::now();
    const Detection detection = detector.detect(cloud);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    const uint64_t digest = detection_digest(detection);
    if (!input.digest) {
      input.digest = digest;
    } else if (*input.digest != digest) {
      ++mismatches;
      std::cerr << "\nerror: frame " << frame << " (" << input.name << "): result digest "
                << digest_hex(digest) << " differs from the first run's "
                << digest_hex(*input.digest) << "\n";
    }
    const size_t rss = resident_set_bytes();
    if (frame + 1 == warmup || (warmup == 0 && frame == 0)) {
      baseline_rss = rss;
      baseline_allocations = detector.device_allocation_count();
      baseline_bytes = detector.device_allocated_bytes();
    }
    if (frame >= warmup) {
      max_rss = std::max(max_rss, rss);
      total_ms += ms;
    }
    if (log)
      log << frame << ',' << input.name << ',' << cloud.size() << ',' << detection.num_voxels << ','
          << detection.boxes.size() << ',' << ms << ',' << rss << ','
          << detector.device_allocation_count() << ',' << detector.device_allocated_bytes() << ','
          << digest_hex(digest) << '\n';
    char detail[96];
    std::snprintf(detail, sizeof detail, "RSS %.1f MB, %zu mismatches", megabytes(rss), mismatches);
    progress.update(frame + 1, detail);
  }
  progress.finish();

  uint64_t combined = 0;
  for (const SoakInput& input : inputs)
    combined = combined * 0x100000001B3ull ^ input.digest.value_or(0);
  const size_t final_rss = resident_set_bytes();
  const double growth_mb = megabytes(std::max(max_rss, final_rss)) - megabytes(baseline_rss);
  const bool device_flat = detector.device_allocation_count() == baseline_allocations &&
                           detector.device_allocated_bytes() == baseline_bytes;
  std::printf(
      "frames per second: %.2f (mean %.1f ms)\n"
      "resident memory: %.1f MB after warm-up, max %.1f MB, final %.1f MB (growth %.1f MB, limit "
      "%.0f)\n"
      "device buffers: %zu allocations, %zu bytes after warm-up; %zu, %zu at the end (%s)\n"
      "results: %zu mismatches against each input's first result\n"
      "output digest: %s\n",
      1000.0 * static_cast<double>(iterations) / total_ms,
      total_ms / static_cast<double>(iterations), megabytes(baseline_rss), megabytes(max_rss),
      megabytes(final_rss), growth_mb, max_growth_mb, baseline_allocations, baseline_bytes,
      detector.device_allocation_count(), detector.device_allocated_bytes(),
      device_flat ? "flat" : "GREW", mismatches, digest_hex(combined).c_str());
  for (const SoakInput& input : inputs)
    std::printf("  %-16s %s\n", input.name.c_str(), digest_hex(input.digest.value_or(0)).c_str());
  const bool ok = mismatches == 0 && device_flat && growth_mb <= max_growth_mb;
  if (!ok) std::cerr << "error: soak failed (see above)\n";
  return ok ? 0 : 1;
}

}  // namespace cn3d::cli
