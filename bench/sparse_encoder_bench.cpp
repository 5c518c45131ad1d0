// The 14-layer sparse encoder on real KITTI frames (a reduced frame and a full 360° scan):
// per layer active sites in/out, pairs, device ms, GFLOP/s from the real pairs and the ratio to
// the same-run Eigen SGEMM ceiling; rulebook build time per key; then the whole encoder
// (rulebooks + upload + layers + densify, wall clock) as Google Benchmark cases.
//
//   sparse_encoder_bench [--frames=000000] [--reps=10] [--sweep] [--layouts]
//                        [google benchmark flags]
// --sweep: kernel tunings on layer 8; --layouts: neighbour table vs per-offset pair lists, and
// the sorted-sweep submanifold rulebook vs an open-addressing hash.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <map>
#include <random>
#include <string>

#include "bench/support/sgemm_ceiling.h"
#include "host/io/point_cloud.h"
#include "host/ops/launch.h"
#include "host/ops/sparse_conv_pairs.h"
#include "host/ops/voxel_features.h"
#include "host/sparse/sparse_encoder.h"
#include "host/voxel/voxelizer.h"
#include "runtime/arena.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace {

using namespace cn3d;
using clock_type = std::chrono::steady_clock;

std::filesystem::path kitti_dir() {
  if (const char* env = std::getenv("CN3D_SHARED_DIR"))
    return std::filesystem::path(env) / "data/kitti/training";
  return std::filesystem::path(CN3D_DEFAULT_SHARED_DIR) / "data/kitti/training";
}

rt::Context& context() {
  static rt::Context instance(rt::select_device(rt::list_devices(), rt::device_selector("")),
                              rt::Context::Options{.profiling = true, .extra_build_options = {}});
  return instance;
}

// One frame, everything the benchmarks need, built once.
struct Frame {
  std::string label;
  VoxelGridConfig config;
  VoxelSet voxels;
  rt::BufferArena arena;
  std::unique_ptr<VoxelFeatureEncoder> vfe;
  std::unique_ptr<SparseEncoder> encoder;

  Frame(std::string name, const PointCloud& cloud, const std::vector<SparseLayerSpec>& layers,
        const std::vector<SparseLayerWeights>& weights)
      : label(std::move(name)) {
    Voxelizer voxelizer(config);
    voxelizer.voxelize(cloud, voxels);
    vfe = std::make_unique<VoxelFeatureEncoder>(context(), config, arena);
    encoder = std::make_unique<SparseEncoder>(context(), config, layers, weights, arena);
    arena.allocate(context());
    vfe->run(voxels);
    context().finish();
  }
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// CPU time of every thread of the process (PoCL's workers included): robust to other load.
double process_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

void print_layer_table(Frame& frame, int reps, int threads) {
  auto& ctx = context();
  // The ceiling just before this frame's runs and again after them: the load moves.
  const double ceiling_before = bench::eigen_sgemm_gflops(threads);
  auto& enc = *frame.encoder;
  enc.run(frame.voxels, frame.vfe->features());  // warm-up: JIT, first-touch
  ctx.finish();
  ctx.profiler().reset();
  std::vector<double> wall, rulebooks, cpu;
  std::map<std::string, double> best_wall, best_cpu;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = clock_type::now();
    enc.build_rulebooks(frame.voxels);
    const auto t1 = clock_type::now();
    for (const auto& key : enc.rulebook_keys()) {
      best_wall[key] =
          r == 0 ? enc.rulebook_ms(key) : std::min(best_wall[key], enc.rulebook_ms(key));
      best_cpu[key] =
          r == 0 ? enc.rulebook_ms(key, true) : std::min(best_cpu[key], enc.rulebook_ms(key, true));
    }
    const double c1 = process_cpu_ms();
    enc.run(frame.voxels, frame.vfe->features());
    ctx.finish();
    const auto t2 = clock_type::now();
    cpu.push_back(process_cpu_ms() - c1);
    rulebooks.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
    wall.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
  }
  const auto& timings = ctx.profiler().collect();
  const double ceiling_after = bench::eigen_sgemm_gflops(threads);
  const double ceiling = 0.5 * (ceiling_before + ceiling_after);
  std::printf("\n== %s: %d points in, %d voxels; best of %d runs ==\n", frame.label.c_str(),
              static_cast<int>(frame.voxels.stats.points_in), frame.voxels.num_voxels, reps);
  std::printf("SGEMM ceiling before / after: %.1f / %.1f GFLOP/s (ratios use the mean, %.1f)\n",
              ceiling_before, ceiling_after, ceiling);
  std::printf("%-3s %-24s %-7s %9s %9s %9s %8s %9s %7s\n", "#", "layer", "rulebook", "sites_in",
              "sites_out", "pairs", "ms", "GFLOP/s", "ratio");
  double total_ms = 0.0, total_flop = 0.0;
  const auto& layers = enc.layers();
  for (size_t l = 0; l < layers.size(); ++l) {
    const auto& spec = layers[l];
    const auto& rb = enc.rulebook(spec.rulebook);
    const auto it = timings.find(spec.name);
    const double ms = it == timings.end() ? 0.0 : it->second.min_ms;
    const double flop = 2.0 * static_cast<double>(rb.pairs) * spec.in_channels *
                        static_cast<double>(spec.out_channels);
    total_ms += ms;
    total_flop += flop;
    const double gflops = ms > 0 ? flop / ms * 1e-6 : 0.0;
    std::printf("%-3zu %-24s %-7s %9d %9d %9zu %8.3f %9.1f %7.2f\n", l + 1, spec.name.c_str(),
                spec.rulebook.c_str(), rb.num_in, rb.num_out, rb.pairs, ms, gflops,
                gflops / ceiling);
  }
  const auto bev = timings.find("sparse_to_bev");
  const double bev_ms = bev == timings.end() ? 0.0 : bev->second.min_ms;
  std::printf("    %-24s %46s %8.3f\n", "sparse_to_bev", "", bev_ms);
  std::printf("    %-24s %46s %8.3f %9.1f %7.2f   (%.2f GFLOP)\n", "layers total", "", total_ms,
              total_flop / total_ms * 1e-6, total_flop / total_ms * 1e-6 / ceiling,
              total_flop * 1e-9);
  std::printf("rulebook build (host, ms: wall / thread CPU, best of the runs):");
  double sum = 0.0, sum_cpu = 0.0;
  for (const auto& key : enc.rulebook_keys()) {
    std::printf(" %s=%.2f/%.2f", key.c_str(), best_wall[key], best_cpu[key]);
    sum += best_wall[key];
    sum_cpu += best_cpu[key];
  }
  std::printf("  sum=%.2f/%.2f\n", sum, sum_cpu);
  std::printf(
      "all rulebooks (wall, median): %.3f ms; whole encoder run() + finish: wall median %.3f ms, "
      "best %.3f ms; process CPU (all threads) best %.3f ms\n",
      median(rulebooks), median(wall), *std::min_element(wall.begin(), wall.end()),
      *std::min_element(cpu.begin(), cpu.end()));
  // Issue 16's goal for the whole encoder, stated against this machine rather than in fixed
  // milliseconds: the host's rulebook time plus the layers' FLOPs at the same-run SGEMM ceiling,
  // which is what an encoder would take whose GEMMs ran at the ceiling with nothing else.
  const double bound_ms = median(rulebooks) + total_flop / (ceiling * 1e6);
  std::printf(
      "encoder bound (rulebooks %.3f ms + %.2f GFLOP at the ceiling %.3f ms) = %.3f ms; "
      "whole encoder / bound = %.2f (goal <= 1.20)\n",
      median(rulebooks), total_flop * 1e-9, total_flop / (ceiling * 1e6), bound_ms,
      median(wall) / bound_ms);
  std::printf("sites per stage:");
  for (int s = 0; s < enc.num_stages(); ++s)
    std::printf(" %d (cap %d)", enc.sites(s).size(), enc.site_capacity(s));
  std::printf("\n");
  ctx.profiler().reset();
}

// Kernel tunings on the real rulebook of one layer (docs/sparse-encoder.md).
void sweep_tunings(Frame& frame, size_t layer, double ceiling) {
  auto& ctx = context();
  auto& enc = *frame.encoder;
  const auto& spec = enc.layers()[layer];
  const auto& rb = enc.rulebook(spec.rulebook);
  const int in_stride = layer == 0 ? 4 : enc.conv(layer - 1).out_stride();
  std::vector<float> host_in(static_cast<size_t>(rb.num_in) * static_cast<size_t>(in_stride), 0.5f);
  rt::Buffer<float> in(ctx, host_in.size());
  in.write(ctx.queue(), host_in);
  rt::Buffer<int32_t> table(ctx, rb.neighbors.size());
  table.write(ctx.queue(), rb.neighbors);
  const auto weights = random_sparse_encoder_weights(enc.layers(), 42);
  std::printf("\n== tuning sweep, layer %zu %s (%d -> %d sites, %zu pairs) ==\n", layer + 1,
              spec.name.c_str(), rb.num_in, rb.num_out, rb.pairs);
  const double flop = 2.0 * static_cast<double>(rb.pairs) * spec.in_channels * spec.out_channels;
  for (int vector : {8, 16})
    for (int sites : {1, 4, 16, 32})
      for (int blocks : {2, 4, 8})
        for (bool pair : {false, true}) {
          SparseConvTuning t{sites, blocks, pair, SparseConvTuning{}.local_size, vector};
          const std::string name = "sweep";
          SparseConv conv(
              ctx, {spec.in_channels, in_stride, spec.out_channels, spec.geometry().volume()},
              weights[layer].weight, weights[layer].bn, name, t);
          rt::Buffer<float> out(ctx, static_cast<size_t>(rb.num_out) * conv.out_stride());
          conv.run(in, rb.num_in, table, rb.num_out, out);
          ctx.finish();
          ctx.profiler().reset();
          double cpu_ms = 1e30;
          for (int r = 0; r < 5; ++r) {
            const double c0 = process_cpu_ms();
            conv.run(in, rb.num_in, table, rb.num_out, out);
            ctx.finish();
            cpu_ms = std::min(cpu_ms, process_cpu_ms() - c0);
          }
          const auto& timings = ctx.profiler().collect();
          const double ms = timings.at(name).min_ms;
          std::printf(
              "vector %2d sites %2d blocks %d pair %d (used %d): %8.3f ms %7.1f GFLOP/s ratio %.2f "
              "| cpu %8.3f ms %7.1f GFLOP/cpu-s\n",
              conv.vector_width(), sites, blocks, pair ? 1 : 0, conv.pair_tile() ? 1 : 0, ms,
              flop / ms * 1e-6, flop / ms * 1e-6 / ceiling, cpu_ms, flop / cpu_ms * 1e-6);
          ctx.profiler().reset();
        }
}

// The per-offset pair-list layout (kernels/sparse_conv_pairs.cl) on the same rulebook: 27
// launches per layer, no empty entries to skip. Only its GEMM launches are timed (a lower
// bound for that layout: it also needs a bias and a LeakyReLU pass), against the encoder's
// kernel (bias and LeakyReLU included), both as process CPU ms (PoCL's threads included)
// around enqueue + finish, best of 3: robust to the other load on the machine.
void compare_pair_lists(Frame& frame, double ceiling) {
  auto& ctx = context();
  auto& enc = *frame.encoder;
  std::printf("\n== layout: neighbour table (encoder) vs per-offset pair lists, %s ==\n",
              frame.label.c_str());
  double table_total = 0.0, pairs_total = 0.0, flop_total = 0.0;
  for (size_t l = 0; l < enc.layers().size(); ++l) {
    const auto& spec = enc.layers()[l];
    const auto& rb = enc.rulebook(spec.rulebook);
    const int kvol = spec.geometry().volume();
    const int in_stride = l == 0 ? 4 : enc.conv(l - 1).out_stride();
    const std::vector<float> weight(
        static_cast<size_t>(kvol) * spec.in_channels * spec.out_channels, 0.01f);
    SparseConvPairLists pairs(ctx, rb.neighbors, rb.num_out, kvol, spec.in_channels, in_stride,
                              spec.out_channels, weight);
    rt::Buffer<float> in(ctx, static_cast<size_t>(rb.num_in) * static_cast<size_t>(in_stride));
    in.fill(ctx.queue(), 0.5f);
    rt::Buffer<float> out(
        ctx, static_cast<size_t>(rb.num_out) * static_cast<size_t>(pairs.out_stride()));
    out.fill(ctx.queue(), 0.0f);
    double pairs_best = 1e30;
    for (int rep = 0; rep < 3; ++rep) {
      ctx.finish();
      const double c0 = process_cpu_ms();
      pairs.enqueue(in, out);
      ctx.finish();
      pairs_best = std::min(pairs_best, process_cpu_ms() - c0);
    }
    const auto weights = random_sparse_encoder_weights({spec}, 1);
    SparseConv conv(ctx, {spec.in_channels, in_stride, spec.out_channels, kvol}, weights[0].weight,
                    weights[0].bn, "table");
    rt::Buffer<int32_t> table(ctx, rb.neighbors.size());
    table.write(ctx.queue(), rb.neighbors);
    double table_best = 1e30;
    for (int rep = 0; rep < 3; ++rep) {
      ctx.finish();
      const double c0 = process_cpu_ms();
      conv.run(in, rb.num_in, table, rb.num_out, out);
      ctx.finish();
      table_best = std::min(table_best, process_cpu_ms() - c0);
    }
    ctx.profiler().reset();
    const double flop = 2.0 * static_cast<double>(rb.pairs) * spec.in_channels * spec.out_channels;
    std::printf(
        "%-3zu %-24s table %8.3f cpu-ms (%5.1f GFLOP/cpu-s)   pairs %8.3f cpu-ms (%5.1f "
        "GFLOP/cpu-s)\n",
        l + 1, spec.name.c_str(), table_best, flop / table_best * 1e-6, pairs_best,
        flop / pairs_best * 1e-6);
    table_total += table_best;
    pairs_total += pairs_best;
    flop_total += flop;
  }
  std::printf("    total: table %.2f cpu-ms, pair lists %.2f cpu-ms\n", table_total, pairs_total);
  (void)ceiling;
}

// The open-addressing hash alternative for the submanifold rulebook (docs/sparse-encoder.md):
// linear probing over the linear site keys (table 4x the sites, multiplicative hash), then 13
// lookups per site with the same symmetry as the sweep. Timed against the sorted sweep the
// encoder uses (sort included for stage 0), both in thread CPU time, best of 5.
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

void hash_submanifold(const sparse::SiteSet& sites, std::vector<int64_t>& slot_keys,
                      std::vector<int32_t>& slot_values, std::vector<int32_t>& table) {
  const size_t n = static_cast<size_t>(sites.size());
  size_t capacity = 64;
  while (capacity < 4 * n) capacity *= 2;
  const uint64_t mask = capacity - 1;
  slot_keys.assign(capacity, -1);
  slot_values.resize(capacity);
  const auto& g = sites.grid;
  const auto slot_of = [&](int64_t key) {
    return (static_cast<uint64_t>(key) * 0x9E3779B97F4A7C15ull) >> 20 & mask;
  };
  for (size_t i = 0; i < n; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    const int64_t key = g.key(c[0], c[1], c[2], c[3]);
    uint64_t s = slot_of(key);
    while (slot_keys[s] != -1) s = (s + 1) & mask;
    slot_keys[s] = key;
    slot_values[s] = static_cast<int32_t>(i);
  }
  table.assign(n * 27, -1);
  for (size_t i = 0; i < n; ++i) {
    const int32_t* c = &sites.coords[i * 4];
    table[i * 27 + 13] = static_cast<int32_t>(i);
    for (int k = 0; k < 13; ++k) {
      const int dz = k / 9 - 1, dy = k / 3 % 3 - 1, dx = k % 3 - 1;
      const int z = c[1] + dz, y = c[2] + dy, x = c[3] + dx;
      if (z < 0 || z >= g.depth || y < 0 || y >= g.height || x < 0 || x >= g.width) continue;
      const int64_t key = g.key(c[0], z, y, x);
      for (uint64_t s = slot_of(key); slot_keys[s] != -1; s = (s + 1) & mask)
        if (slot_keys[s] == key) {
          const int32_t j = slot_values[s];
          table[i * 27 + static_cast<size_t>(k)] = j;
          table[static_cast<size_t>(j) * 27 + static_cast<size_t>(26 - k)] =
              static_cast<int32_t>(i);
          break;
        }
    }
  }
}

void compare_hash(Frame& frame) {
  auto& enc = *frame.encoder;
  enc.build_rulebooks(frame.voxels);
  std::printf("\n== submanifold rulebook: sorted sweep (encoder) vs open-addressing hash, %s ==\n",
              frame.label.c_str());
  sparse::RulebookBuilder builder;
  std::vector<int64_t> slot_keys;
  std::vector<int32_t> slot_values, table;
  for (int stage = 0; stage < 4; ++stage) {
    const sparse::SiteSet& sites = enc.sites(stage);
    const std::string key = "subm" + std::to_string(stage);
    double sweep = 1e30, hash = 1e30;
    sparse::SortedSites sorted;
    sparse::Rulebook rb;
    for (int rep = 0; rep < 5; ++rep) {
      double t0 = thread_cpu_ms();
      if (stage == 0) {
        builder.sort(sites, sorted);
      } else {
        sorted.index.clear();
        sorted.keys.resize(static_cast<size_t>(sites.size()));
        for (int i = 0; i < sites.size(); ++i) {
          const int32_t* c = &sites.coords[static_cast<size_t>(i) * 4];
          sorted.keys[static_cast<size_t>(i)] = sites.grid.key(c[0], c[1], c[2], c[3]);
        }
      }
      builder.submanifold(sites, sorted, {}, rb);
      sweep = std::min(sweep, thread_cpu_ms() - t0);
      t0 = thread_cpu_ms();
      hash_submanifold(sites, slot_keys, slot_values, table);
      hash = std::min(hash, thread_cpu_ms() - t0);
    }
    std::printf("%s: %d sites, sweep %.3f ms, hash %.3f ms, same table: %s\n", key.c_str(),
                sites.size(), sweep, hash, table == rb.neighbors ? "yes" : "NO");
  }
}

void bench_encoder(benchmark::State& state, Frame* frame) {
  auto& ctx = context();
  frame->encoder->run(frame->voxels, frame->vfe->features());
  ctx.finish();
  for (auto _ : state) {
    frame->encoder->run(frame->voxels, frame->vfe->features());
    ctx.finish();
  }
  ctx.profiler().reset();
  state.counters["voxels"] = frame->voxels.num_voxels;
}

void bench_rulebooks(benchmark::State& state, Frame* frame) {
  for (auto _ : state) frame->encoder->build_rulebooks(frame->voxels);
  state.counters["voxels"] = frame->voxels.num_voxels;
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  std::vector<std::string> ids = {"000000"};
  int reps = 10;
  bool sweep = false;
  bool layouts = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg.rfind("--frames=", 0) == 0) {
      ids.clear();
      std::string list = arg.substr(9);
      for (size_t p = 0; p != std::string::npos;) {
        const size_t q = list.find(',', p);
        ids.push_back(list.substr(p, q == std::string::npos ? q : q - p));
        p = q == std::string::npos ? q : q + 1;
      }
    } else if (arg.rfind("--reps=", 0) == 0) {
      reps = std::max(1, std::stoi(arg.substr(7)));
    } else if (arg == "--sweep") {
      sweep = true;
    } else if (arg == "--layouts") {
      layouts = true;
    }
  }
  std::cout << "device: " << context().device().summary() << std::endl;
  const int threads = bench::device_thread_count();
  const double ceiling = bench::eigen_sgemm_gflops(threads);
  std::printf("Eigen SGEMM ceiling (1024^3, %d threads): %.1f GFLOP/s\n", threads, ceiling);

  const auto dir = kitti_dir();
  if (!std::filesystem::is_directory(dir / "velodyne_reduced")) {
    std::cerr << "KITTI frames not found under " << dir << "\n";
    return 1;
  }
  const auto layers = kitti_sparse_encoder_layers();
  const auto weights = random_sparse_encoder_weights(layers, 42);
  std::vector<std::unique_ptr<Frame>> frames;
  for (const auto& id : ids) {
    for (const char* kind : {"velodyne_reduced", "velodyne"}) {
      const auto path = dir / kind / (id + ".bin");
      if (!std::filesystem::exists(path)) continue;
      const std::string label =
          std::string(kind == std::string("velodyne") ? "full_" : "reduced_") + id;
      frames.push_back(std::make_unique<Frame>(label, read_point_file(path), layers, weights));
    }
  }
  for (auto& frame : frames) print_layer_table(*frame, reps, threads);
  if (sweep && !frames.empty()) sweep_tunings(*frames.front(), 7, ceiling);
  if (layouts && !frames.empty()) {
    compare_pair_lists(*frames.front(), ceiling);
    for (auto& frame : frames) compare_hash(*frame);
  }
  std::printf("\n");
  for (auto& frame : frames) {
    benchmark::RegisterBenchmark(("sparse_encoder/" + frame->label).c_str(), bench_encoder,
                                 frame.get())
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("sparse_rulebooks/" + frame->label).c_str(), bench_rulebooks,
                                 frame.get())
        ->Unit(benchmark::kMillisecond);
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
