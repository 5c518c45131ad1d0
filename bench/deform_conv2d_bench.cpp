// DCNv2 at the CenterNet3D shape (spec §3: 128 -> 128, 3x3, 200 x 176) on the benchmark device:
// kernel time from profiling events, GFLOP/s counted as 2 * Cout * Cin * 9 * H * W, and the ratio
// to Eigen's SGEMM measured in the same run with the device's thread count. Several tunables are
// registered so the default's choice can be re-checked on another machine.
#include <benchmark/benchmark.h>
#include <Eigen/Dense>

#include <sys/resource.h>

#include <iostream>
#include <span>
#include <string>
#include <vector>

#include "bench/support/sgemm_ceiling.h"
#include "host/ops/deform_conv2d.h"
#include "runtime/buffer.h"
#include "runtime/context.h"
#include "runtime/device.h"
#include "tests/support/random.h"

namespace {

// User + system CPU seconds of the whole process (all PoCL worker threads included): less
// sensitive than wall time to other processes sharing the cores.
double process_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec) * 1e-6;
}

cn3d::rt::Context& context() {
  static cn3d::rt::Context instance(
      cn3d::rt::select_device(cn3d::rt::list_devices(), cn3d::rt::device_selector("")),
      cn3d::rt::Context::Options{.profiling = true, .extra_build_options = {}});
  return instance;
}

// The same Eigen SGEMM as the ceiling (n = 1024, same thread count), rated per CPU-second of
// the process, to compare with GFLOP_per_cpu_s when the machine is shared (wall-clock ratios
// then depend on what the other processes do during each measurement).
double eigen_sgemm_gflop_per_cpu_second(int threads, int n = 1024) {
  Eigen::setNbThreads(threads);
  const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n);
  const Eigen::MatrixXf b = Eigen::MatrixXf::Random(n, n);
  Eigen::MatrixXf c(n, n);
  c.noalias() = a * b;  // warm-up
  constexpr int kReps = 5;
  const double start = process_cpu_seconds();
  for (int rep = 0; rep < kReps; ++rep) c.noalias() = a * b;
  const double seconds = process_cpu_seconds() - start;
  benchmark::DoNotOptimize(c.data());
  return 2.0 * n * n * static_cast<double>(n) * kReps / seconds * 1e-9;
}

double sgemm_ceiling() {
  static const double gflops = cn3d::bench::eigen_sgemm_gflops(cn3d::bench::device_thread_count());
  return gflops;
}

// CHW8 buffers are filled directly (layout does not matter for timing, except that padding
// channels of the offset map are left random: the kernel never reads them).
void bench_dcn(benchmark::State& state, cn3d::DeformConv2dTunables tunables, int channels,
               int out_channels, int height, int width) {
  auto& ctx = context();
  cn3d::DeformConv2dParams params;
  params.in_channels = channels;
  params.out_channels = out_channels;
  params.weight =
      cn3d::test::random_vector(static_cast<size_t>(out_channels) * channels * 9, 1, -0.05f, 0.05f);
  params.bias = cn3d::test::random_vector(static_cast<size_t>(out_channels), 2, -0.1f, 0.1f);
  cn3d::BatchNorm bn;
  bn.weight = cn3d::test::random_vector(static_cast<size_t>(out_channels), 3, 0.5f, 1.5f);
  bn.bias = cn3d::test::random_vector(static_cast<size_t>(out_channels), 4, -0.1f, 0.1f);
  bn.running_mean = cn3d::test::random_vector(static_cast<size_t>(out_channels), 5, -0.1f, 0.1f);
  bn.running_var = cn3d::test::random_vector(static_cast<size_t>(out_channels), 6, 0.5f, 1.5f);
  params.batch_norm = bn;
  cn3d::DeformConv2d op(ctx, params, height, width, tunables);
  const auto in = cn3d::test::random_vector(op.input_shape().padded_size(), 7, -1.0f, 1.0f);
  const auto om = cn3d::test::random_vector(op.offset_mask_shape().padded_size(), 8, -2.0f, 2.0f);
  cn3d::rt::Buffer<float> input(ctx, in.size());
  cn3d::rt::Buffer<float> offset_mask(ctx, om.size());
  cn3d::rt::Buffer<float> output(ctx, op.output_shape().padded_size());
  input.write(ctx.queue(), std::span<const float>(in));
  offset_mask.write(ctx.queue(), std::span<const float>(om));
  op.run(input, offset_mask, output);  // JIT + warm-up
  ctx.finish();
  ctx.profiler().reset();
  const double cpu_start = process_cpu_seconds();
  for (auto _ : state) {
    op.run(input, offset_mask, output);
    ctx.finish();
  }
  const double cpu_seconds = process_cpu_seconds() - cpu_start;
  // CPU-time rate: GFLOP per CPU-second summed over threads, i.e. per-core efficiency.
  state.counters["cpu_ms"] = cpu_seconds * 1e3 / static_cast<double>(state.iterations());
  state.counters["GFLOP_per_cpu_s"] =
      op.flops() * static_cast<double>(state.iterations()) / cpu_seconds * 1e-9;
  const auto& timings = ctx.profiler().collect();
  const auto it = timings.find("deform_conv2d_3x3");
  if (it != timings.end() && it->second.count > 0) {
    const double ms = it->second.total_ms / static_cast<double>(it->second.count);
    const double gflops = op.flops() / (ms * 1e-3) * 1e-9;
    state.counters["kernel_ms"] = ms;
    state.counters["min_ms"] = it->second.min_ms;
    state.counters["GFLOPs"] = gflops;
    // The ceiling is re-measured right after this benchmark's loop, so that both numbers see the
    // same machine load.
    const double ceiling = cn3d::bench::eigen_sgemm_gflops(cn3d::bench::device_thread_count());
    state.counters["sgemm_GFLOPs"] = ceiling;
    state.counters["ratio"] = gflops / ceiling;
    const double cpu_ceiling = eigen_sgemm_gflop_per_cpu_second(cn3d::bench::device_thread_count());
    state.counters["sgemm_GFLOP_per_cpu_s"] = cpu_ceiling;
    state.counters["cpu_ratio"] =
        op.flops() * static_cast<double>(state.iterations()) / cpu_seconds * 1e-9 / cpu_ceiling;
  }
  ctx.profiler().reset();
}

void add(const std::string& name, cn3d::DeformConv2dTunables t, int c, int h, int w, int cout = 0) {
  benchmark::RegisterBenchmark(name.c_str(), bench_dcn, t, c, cout > 0 ? cout : c, h, w)
      ->Unit(benchmark::kMillisecond)
      ->MinTime(2.0)
      ->UseRealTime();
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  std::cout << "device: " << context().device().summary() << "\n"
            << "threads: " << cn3d::bench::device_thread_count() << ", Eigen SGEMM at start "
            << sgemm_ceiling() << " GFLOP/s" << std::endl;
  const auto def = cn3d::default_deform_conv2d_tunables(context().device());
  add("dcnv2_128x200x176/default", def, 128, 200, 176);
  // Few output channels: the sampling phase dominates, which bounds its share at 128 -> 128.
  add("dcnv2_128to16x200x176/default", def, 128, 200, 176, 16);
  struct Staged {
    int pix_tile, pix_sub, co_tile, taps_per_block = 9, vector = 8;
  };
  // Register tiles of pix_sub x co_tile/8 float8 accumulators (AVX2 has 16 registers), or
  // pix_sub x co_tile/16 float16 ones (AVX-512 has 32).
  // name suffix: p pixels per work-item, s register-tile pixels, co register-tile channels,
  // k taps per K block, _v16 float16 accumulators (the last seven).
  const std::vector<Staged> staged = {
      {8, 4, 16},        {16, 4, 16},       {8, 2, 16},         {8, 4, 8},
      {16, 8, 8},        {12, 6, 16},       {6, 6, 16},         {14, 7, 16},
      {12, 3, 32},       {6, 3, 32},        {8, 4, 16, 1},      {16, 4, 16, 1},
      {16, 4, 16, 3},    {12, 6, 16, 1},    {24, 6, 16, 1},     {32, 4, 16, 1},
      {12, 3, 32, 1},    {8, 4, 16, 9, 16}, {8, 4, 32, 9, 16},  {16, 8, 16, 9, 16},
      {8, 8, 16, 9, 16}, {8, 4, 48, 9, 16}, {12, 6, 32, 9, 16}, {8, 4, 32, 1, 16}};
  for (const Staged s : staged) {
    cn3d::DeformConv2dTunables t;
    t.pix_tile = s.pix_tile;
    t.pix_sub = s.pix_sub;
    t.co_tile = s.co_tile;
    t.taps_per_block = s.taps_per_block;
    t.vector = s.vector;
    add("dcnv2_128x200x176/staged_p" + std::to_string(s.pix_tile) + "_s" +
            std::to_string(s.pix_sub) + "_co" + std::to_string(s.co_tile) + "_k" +
            std::to_string(s.taps_per_block) + (s.vector == 16 ? "_v16" : ""),
        t, 128, 200, 176);
  }
  for (const int co_tile : {8, 16}) {
    cn3d::DeformConv2dTunables t;
    t.stage_columns = false;
    t.pix_sub = 4;
    t.co_tile = co_tile;
    add("dcnv2_128x200x176/direct_s4_co" + std::to_string(co_tile), t, 128, 200, 176);
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
