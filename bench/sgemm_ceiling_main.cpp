// Prints this machine's SGEMM ceiling (Eigen) and FMA peak, both with the OpenCL CPU device's
// thread count, so a run of `centernet3d bench` can be set beside them measured in the same
// session (bench/detector_bench.sh).
#include <cstdio>

#include "bench/support/fma_peak.h"
#include "bench/support/sgemm_ceiling.h"

int main() {
  const int threads = cn3d::bench::device_thread_count();
  std::printf("eigen_sgemm_gflops %.1f threads %d\n", cn3d::bench::eigen_sgemm_gflops(threads),
              threads);
  std::printf("fma_peak_gflops %.1f threads %d lanes %d\n", cn3d::bench::fma_peak_gflops(threads),
              threads, cn3d::bench::fma_peak_lanes());
  return 0;
}
