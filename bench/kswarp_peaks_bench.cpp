// The fused KSWarp + max-pool + peaks kernel at KITTI's 400 x 352 output map, C = 1 and C = 3,
// every KSWarp form, on two inputs:
//   scene:  what a trained head gives: heatmaps at the background prior (sigmoid(−7.94) with a
//           little noise) with 25 objects' center and corner blobs, plausible car regressions;
//   random: uniform random heatmaps and box sizes: every pixel above the threshold and ~1/9 of
//           them local maxima, the worst case for candidate output and the host's top-K.
// The timed loop is one frame's decode: counter reset, kernel, candidate read-back and top-K
// (op.run); kernel_ms is the kernel alone from its profiling events. The op is gather-bound (no
// meaningful FLOP count), so the same-run SGEMM ceiling is printed as the machine-load reference.
#include <benchmark/benchmark.h>

#include <time.h>

#include <cmath>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "bench/support/sgemm_ceiling.h"
#include "host/ops/kswarp_peaks.h"
#include "runtime/arena.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace {

constexpr int kRows = 400, kCols = 352;

double process_cpu_seconds() {
  timespec now{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &now);
  return static_cast<double>(now.tv_sec) + 1e-9 * static_cast<double>(now.tv_nsec);
}

cn3d::rt::Context& context() {
  static cn3d::rt::Context instance(
      cn3d::rt::select_device(cn3d::rt::list_devices(), cn3d::rt::device_selector("")),
      cn3d::rt::Context::Options{.profiling = true, .extra_build_options = {}});
  return instance;
}

// Planar host maps of a Split head: center [C], corner [C], xy [2], z, dim [3], dir [2].
struct HostMaps {
  std::vector<float> center, corner, xy, z, dim, dir;
};

HostMaps make_maps(int num_classes, bool random, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  const size_t plane = static_cast<size_t>(kRows) * kCols;
  HostMaps maps;
  maps.center.resize(plane * num_classes);
  maps.corner.resize(plane * num_classes);
  maps.xy.resize(2 * plane);
  maps.z.resize(plane);
  maps.dim.resize(3 * plane);
  maps.dir.resize(2 * plane);
  for (auto& v : maps.xy) v = unit(rng);
  for (auto& v : maps.z) v = -1.0f + 0.3f * unit(rng);
  for (size_t p = 0; p < plane; ++p) {
    // Random headings for the random input; a smooth heading field for the scene.
    const auto row = static_cast<float>(p / kCols), col = static_cast<float>(p % kCols);
    const float angle = random ? 6.2831853f * unit(rng) : 0.01f * col + 0.02f * row;
    maps.dir[p] = 0.9f * std::cos(angle);
    maps.dir[plane + p] = 0.9f * std::sin(angle);
    maps.dim[p] = random ? 40.0f * unit(rng) : 3.6f + unit(rng);                 // l
    maps.dim[plane + p] = random ? 40.0f * unit(rng) : 1.6f + 0.3f * unit(rng);  // w
    maps.dim[2 * plane + p] = 1.5f;
  }
  if (random) {
    for (auto& v : maps.center) v = unit(rng);
    for (auto& v : maps.corner) v = unit(rng);
    return maps;
  }
  const float prior = 1.0f / (1.0f + std::exp(7.94f));
  for (auto& v : maps.center) v = prior * (0.5f + unit(rng));
  for (auto& v : maps.corner) v = prior * (0.5f + unit(rng));
  auto blob = [&](std::vector<float>& map, int c, float u, float v, float peak) {
    for (int r = std::max(0, static_cast<int>(v) - 4); r < std::min(kRows, static_cast<int>(v) + 5);
         ++r)
      for (int q = std::max(0, static_cast<int>(u) - 4);
           q < std::min(kCols, static_cast<int>(u) + 5); ++q) {
        const float du = static_cast<float>(q) - u, dv = static_cast<float>(r) - v;
        const float d2 = du * du + dv * dv;
        float& value = map[(static_cast<size_t>(c) * kRows + r) * kCols + q];
        value = std::max(value, peak * std::exp(-d2 / 2.0f));
      }
  };
  for (int object = 0; object < 25; ++object) {
    const int c = object % num_classes;
    const float u = 10.0f + (kCols - 20) * unit(rng), v = 10.0f + (kRows - 20) * unit(rng);
    blob(maps.center, c, u, v, 0.8f);
    for (int k = 0; k < 4; ++k)
      blob(maps.corner, c, u + (k % 2 ? 9.0f : -9.0f), v + (k / 2 ? 4.0f : -4.0f), 0.7f);
  }
  return maps;
}

cn3d::rt::Buffer<float> upload(const std::vector<float>& data) {
  cn3d::rt::Buffer<float> buffer(context(), data.size());
  buffer.write(context().queue(), data);
  return buffer;
}

void bench_kswarp(benchmark::State& state, cn3d::KsWarpForm form, int num_classes, bool random) {
  auto& ctx = context();
  const HostMaps maps = make_maps(num_classes, random, 42);
  cn3d::DecodeParams config;
  config.kswarp = form;
  cn3d::rt::BufferArena arena;
  cn3d::KSWarpPeaks op(ctx, config, num_classes, kRows, kCols, arena);
  arena.allocate(ctx);
  const auto head = cn3d::split_head_outputs(
      upload(maps.center), upload(maps.corner), upload(maps.xy), upload(maps.z), upload(maps.dim),
      upload(maps.dir), cn3d::BoxConvention::kPaper, num_classes, kRows, kCols);
  auto detections = op.run(head);  // builds and warms up
  ctx.profiler().reset();
  const double cpu_start = process_cpu_seconds();
  for (auto _ : state) {
    detections = op.run(head);
    benchmark::DoNotOptimize(detections.data());
  }
  // CPU time of every thread of the process (PoCL's workers included) per frame: on a loaded
  // machine a steadier measure of the work than wall time; on an idle one wall time is about
  // this divided by the thread count.
  state.counters["cpu_ms"] =
      (process_cpu_seconds() - cpu_start) * 1e3 / static_cast<double>(state.iterations());
  const auto& timings = ctx.profiler().collect();
  if (const auto it = timings.find("kswarp_peaks"); it != timings.end() && it->second.count > 0) {
    state.counters["kernel_ms"] = it->second.total_ms / static_cast<double>(it->second.count);
    state.counters["kernel_min_ms"] = it->second.min_ms;
  }
  state.counters["candidates"] = static_cast<double>(op.last_candidate_count());
  state.counters["kept"] = static_cast<double>(detections.size());
  ctx.profiler().reset();
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  std::cout << "device: " << context().device().summary() << std::endl;
  const int threads = cn3d::bench::device_thread_count();
  std::cout << "SGEMM ceiling (Eigen, " << threads
            << " threads, same run): " << cn3d::bench::eigen_sgemm_gflops(threads) << " GFLOP/s"
            << std::endl;
  for (bool random : {false, true}) {
    for (int classes : {1, 3}) {
      for (auto form :
           {cn3d::KsWarpForm::kPaper, cn3d::KsWarpForm::kCode, cn3d::KsWarpForm::kOff}) {
        const std::string name = std::string("kswarp_peaks/") + std::string(cn3d::to_string(form)) +
                                 "/C" + std::to_string(classes) + (random ? "/random" : "/scene");
        benchmark::RegisterBenchmark(name.c_str(), bench_kswarp, form, classes, random)
            ->Unit(benchmark::kMillisecond)
            ->MinTime(0.5);
      }
    }
  }
  benchmark::RunSpecifiedBenchmarks();
  std::cout << "SGEMM ceiling after the run: " << cn3d::bench::eigen_sgemm_gflops(threads)
            << " GFLOP/s" << std::endl;
  benchmark::Shutdown();
  return 0;
}
