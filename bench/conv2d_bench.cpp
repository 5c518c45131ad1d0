// The dense convs of the 2D backbone (spec §3, all but the DCN itself) and of the head (§4) at
// the KITTI shapes: ms per run, GFLOP/s (direct-conv multiply-adds x 2) and the ratio to Eigen's
// SGEMM measured in the same run with the same thread count.
//
// CN3D_CONV_TUNE="tile_w,oc_blocks,local_x[,winograd 0/2/4/6[,gemm_vector 8/16]]" overrides the
// conv2d tunables and
// CN3D_DECONV_TUNE="tile_w,oc_blocks,local_x[,vector 8/16]" the transposed conv's (for tuning
// sweeps).
// GFLOP_per_cpu_s (FLOPs per CPU-second of this process) is the load-independent measure the
// tunables were chosen by on a shared machine.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <functional>
#include <iostream>
#include <random>
#include <span>

#include <sys/resource.h>

#include "bench/support/fma_peak.h"
#include "bench/support/sgemm_ceiling.h"
#include "host/ops/conv2d.h"
#include "host/ops/conv_transpose2d.h"
#include "host/ops/head.h"
#include "runtime/context.h"
#include "runtime/device.h"

namespace {

using cn3d::rt::Buffer;

cn3d::rt::Context& context() {
  static cn3d::rt::Context instance(
      cn3d::rt::select_device(cn3d::rt::list_devices(), cn3d::rt::device_selector("")),
      cn3d::rt::Context::Options{.profiling = true, .extra_build_options = {}});
  return instance;
}

double& sgemm_gflops() {
  static double value = 0.0;
  return value;
}

double& fma_peak_gflops() {
  static double value = 0.0;
  return value;
}

std::optional<cn3d::Conv2dTunables> tunables_from_env() {
  const char* env = std::getenv("CN3D_CONV_TUNE");
  if (env == nullptr) return std::nullopt;
  cn3d::Conv2dTunables t;
  int winograd = 0;  // 0: direct; 2, 4 or 6 (or 1, meaning 2): Winograd F(m x m, 3x3)
  if (std::sscanf(env, "%d,%d,%d,%d,%d", &t.tile_w, &t.oc_blocks, &t.local_x, &winograd,
                  &t.gemm_vector) < 3)
    return std::nullopt;
  if (winograd != 0) {
    t.algorithm = cn3d::Conv2dAlgorithm::kWinograd;
    t.winograd_tile = winograd == 4 || winograd == 6 ? winograd : 2;
  }
  return t;
}

std::vector<float> random_vector(size_t n, float scale, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> dist(-scale, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(rng);
  return v;
}

Buffer<float> random_buffer(size_t n, unsigned seed) {
  Buffer<float> buffer(context(), n);
  buffer.write(context().queue(), std::span<const float>(random_vector(n, 1.0f, seed)));
  return buffer;
}

cn3d::BatchNorm unit_batch_norm(int channels) {
  const auto n = static_cast<size_t>(channels);
  return {std::vector<float>(n, 1.0f), std::vector<float>(n, 0.0f), std::vector<float>(n, 0.0f),
          std::vector<float>(n, 1.0f), 1e-3f};
}

// CPU seconds (user + system) of every thread of this process so far: with the machine shared,
// GFLOP per CPU-second is a load-independent measure of a kernel's efficiency.
double process_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  auto seconds = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + static_cast<double>(t.tv_usec) * 1e-6;
  };
  return seconds(usage.ru_utime) + seconds(usage.ru_stime);
}

// Times `run` (enqueue + finish) and reports ms, GFLOP/s and the ratio to the ceiling.
void time_it(benchmark::State& state, double flops, const std::function<void()>& run) {
  run();  // warm-up: JIT and first touch
  context().finish();
  context().profiler().reset();
  double total = 0.0;
  const double cpu_start = process_cpu_seconds();
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    run();
    context().finish();
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    state.SetIterationTime(seconds);
    total += seconds;
  }
  const double cpu = process_cpu_seconds() - cpu_start;
  const double per_run = total / static_cast<double>(state.iterations());
  state.counters["GFLOP_per_cpu_s"] = flops * static_cast<double>(state.iterations()) / cpu * 1e-9;
  const double gflops = flops / per_run * 1e-9;
  state.counters["ms"] = per_run * 1e3;
  state.counters["GFLOPs"] = gflops;
  state.counters["sgemm_GFLOPs"] = sgemm_gflops();
  state.counters["ratio"] = gflops / sgemm_gflops();
  state.counters["peak_ratio"] = gflops / fma_peak_gflops();
  // Per-kernel time (profiling events), per run: where the time of a multi-kernel op goes.
  for (const auto& [name, timing] : context().profiler().collect())
    state.counters[name + "_ms"] = timing.total_ms / static_cast<double>(state.iterations());
  context().profiler().reset();
}

// forced: the device default (nullopt) or these tunables; CN3D_CONV_TUNE overrides both.
void bench_conv(benchmark::State& state, int cin, int cout, int k, int height, int width, bool bias,
                bool bn, bool leaky, std::optional<cn3d::Conv2dTunables> forced) {
  cn3d::Conv2dParams p;
  p.in_channels = cin;
  p.out_channels = cout;
  p.kernel_size = k;
  p.weight = random_vector(static_cast<size_t>(cout) * cin * k * k, 0.05f, 1);
  if (bias) p.bias = random_vector(static_cast<size_t>(cout), 0.1f, 2);
  if (bn) p.batch_norm = unit_batch_norm(cout);
  p.leaky_relu = leaky;
  std::optional<cn3d::Conv2dTunables> tunables = tunables_from_env();
  if (!tunables) tunables = forced;
  cn3d::Conv2d conv(context(), p, tunables);
  auto input = random_buffer(cn3d::FeatureMapShape{cin, height, width}.padded_size(), 3);
  Buffer<float> output(context(), conv.output_shape(height, width).padded_size());
  time_it(state, conv.flops(height, width), [&] { conv.run(input, height, width, output); });
}

void bench_conv_transpose(benchmark::State& state, int height, int width) {
  cn3d::ConvTranspose2dParams p;
  p.in_channels = 128;
  p.out_channels = 128;
  p.weight = random_vector(128 * 128 * 4, 0.05f, 4);
  p.batch_norm = unit_batch_norm(128);
  std::optional<cn3d::ConvTranspose2dTunables> tunables;
  if (const char* env = std::getenv("CN3D_DECONV_TUNE")) {  // "tile_w,oc_blocks,local_x[,vector]"
    cn3d::ConvTranspose2dTunables t;
    if (std::sscanf(env, "%d,%d,%d,%d", &t.tile_w, &t.oc_blocks, &t.local_x, &t.vector) >= 3)
      tunables = t;
  }
  cn3d::ConvTranspose2d deconv(context(), p, tunables);
  auto input = random_buffer(cn3d::FeatureMapShape{128, height, width}.padded_size(), 5);
  Buffer<float> output(context(), deconv.output_shape(height, width).padded_size());
  time_it(state, deconv.flops(height, width), [&] { deconv.run(input, height, width, output); });
}

// modules: the first `modules` modules of the variant (0: all).
void bench_head(benchmark::State& state, cn3d::HeadVariant variant, int classes, size_t modules,
                int height, int width) {
  auto params = cn3d::head_module_shapes(variant, classes);
  if (modules > 0) params.resize(modules);
  unsigned seed = 10;
  for (auto& m : params) {
    m.hidden_weight = random_vector(128 * 128 * 9, 0.05f, seed++);
    m.hidden_bias = random_vector(128, 0.1f, seed++);
    m.out_weight = random_vector(static_cast<size_t>(m.out_channels) * 128, 0.1f, seed++);
    m.out_bias = random_vector(static_cast<size_t>(m.out_channels), 0.1f, seed++);
  }
  cn3d::rt::BufferArena arena;
  cn3d::Head head(context(), params, height, width, arena, tunables_from_env());
  arena.allocate(context());
  auto input = random_buffer(cn3d::FeatureMapShape{128, height, width}.padded_size(), 6);
  time_it(state, head.flops(), [&] { head.run(input); });
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  const int threads = cn3d::bench::device_thread_count();
  sgemm_gflops() = cn3d::bench::eigen_sgemm_gflops(threads);
  fma_peak_gflops() = cn3d::bench::fma_peak_gflops(threads);
  std::cout << "device: " << context().device().summary() << "\nEigen SGEMM (" << threads
            << " threads): " << sgemm_gflops() << " GFLOP/s\nFMA peak (" << threads << " threads, "
            << cn3d::bench::fma_peak_lanes() << " lanes): " << fma_peak_gflops() << " GFLOP/s"
            << std::endl;
  auto reg = [](const char* name, auto fn, auto... args) {
    benchmark::RegisterBenchmark(name, fn, args...)
        ->UseManualTime()
        ->Unit(benchmark::kMillisecond)
        ->MinTime(1.0);
  };
  // §3: blocks.0.{0,3,6,9} (one of the four identical layers), the offset conv, the deconv.
  // "default" is what default_conv2d_tunables picks for the device (Winograd on a CPU);
  // "direct" forces the direct kernel with its best CPU tile (4 pixels x 16 channels);
  // "winograd2" / "winograd4" / "winograd6" force F(2x2, 3x3) / F(4x4, 3x3) / F(6x6, 3x3) with
  // the float8 CPU GEMM tile (2 tiles x 32 channels; "default" takes the float16 one where the
  // device's native float vector is 16 wide).
  using Tunables = cn3d::Conv2dTunables;
  const auto def = std::optional<Tunables>();
  const auto direct = std::optional(Tunables{.tile_w = 4, .oc_blocks = 2, .local_x = 8});
  const auto winograd = [](int m) {
    return std::optional(Tunables{.tile_w = 2,
                                  .oc_blocks = 4,
                                  .local_x = 8,
                                  .algorithm = cn3d::Conv2dAlgorithm::kWinograd,
                                  .winograd_tile = m});
  };
  reg("backbone_conv3x3_bn_leaky/default/128x200x176", bench_conv, 128, 128, 3, 200, 176, false,
      true, true, def);
  reg("backbone_conv3x3_bn_leaky/direct/128x200x176", bench_conv, 128, 128, 3, 200, 176, false,
      true, true, direct);
  reg("backbone_conv3x3_bn_leaky/winograd2/128x200x176", bench_conv, 128, 128, 3, 200, 176, false,
      true, true, winograd(2));
  reg("backbone_conv3x3_bn_leaky/winograd4/128x200x176", bench_conv, 128, 128, 3, 200, 176, false,
      true, true, winograd(4));
  reg("backbone_conv3x3_bn_leaky/winograd6/128x200x176", bench_conv, 128, 128, 3, 200, 176, false,
      true, true, winograd(6));
  reg("offset_conv3x3_bias/default/128to27x200x176", bench_conv, 128, 27, 3, 200, 176, true, false,
      false, def);
  reg("offset_conv3x3_bias/direct/128to27x200x176", bench_conv, 128, 27, 3, 200, 176, true, false,
      false, direct);
  reg("conv_transpose2x2_bn_leaky/128x200x176to400x352", bench_conv_transpose, 200, 176);
  // §4: one head module's 3x3 (128 -> 128, bias, LeakyReLU) and its 1x1 (Merge reg: 128 -> 8),
  // then the whole heads (wide 3x3 + 1x1s + activations).
  reg("head_module_conv3x3_bias_leaky/default/128x400x352", bench_conv, 128, 128, 3, 400, 352, true,
      false, true, def);
  reg("head_module_conv3x3_bias_leaky/direct/128x400x352", bench_conv, 128, 128, 3, 400, 352, true,
      false, true, direct);
  reg("head_module_conv3x3_bias_leaky/winograd4/128x400x352", bench_conv, 128, 128, 3, 400, 352,
      true, false, true, winograd(4));
  reg("head_module_conv3x3_bias_leaky/winograd6/128x400x352", bench_conv, 128, 128, 3, 400, 352,
      true, false, true, winograd(6));
  reg("head_one_module_center_C1/400x352", bench_head, cn3d::HeadVariant::kSplit, 1, size_t{1}, 400,
      352);
  reg("head_merge_C1/400x352", bench_head, cn3d::HeadVariant::kMerge, 1, size_t{0}, 400, 352);
  reg("head_split_C1/400x352", bench_head, cn3d::HeadVariant::kSplit, 1, size_t{0}, 400, 352);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
