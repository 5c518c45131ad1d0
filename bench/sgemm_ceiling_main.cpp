// Prints this machine's SGEMM ceiling (Eigen, the OpenCL CPU device's thread count), so a run of
// `centernet3d bench` can be set beside a ceiling measured in the same session
// (bench/detector_bench.sh).
#include <cstdio>

#include "bench/support/sgemm_ceiling.h"

int main() {
  const int threads = cn3d::bench::device_thread_count();
  std::printf("eigen_sgemm_gflops %.1f threads %d\n", cn3d::bench::eigen_sgemm_gflops(threads),
              threads);
  return 0;
}
