#include "bench/support/sgemm_ceiling.h"

// This file alone is built with -march=native (the ceiling must be the machine's real SGEMM),
// so Eigen's templates instantiated here differ from the same templates instantiated in the
// rest of the program, and the linker keeps one copy of each (an ODR violation: the benches
// that also use Eigen crashed in free() on memory from the other copy's aligned malloc).
// Renaming the namespace in this file keeps its instantiations apart.
#define Eigen EigenNativeCeiling
#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <string>
#include <thread>

namespace cn3d::bench {

int device_thread_count() {
  if (const char* env = std::getenv("POCL_MAX_PTHREAD_COUNT")) {
    const int n = std::atoi(env);
    if (n > 0) return n;
  }
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

double eigen_sgemm_gflops(int threads, int n) {
  Eigen::setNbThreads(threads);
  const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n);
  const Eigen::MatrixXf b = Eigen::MatrixXf::Random(n, n);
  Eigen::MatrixXf c(n, n);
  c.noalias() = a * b;  // warm-up
  double best = 1e30;
  for (int rep = 0; rep < 5; ++rep) {
    const auto start = std::chrono::steady_clock::now();
    c.noalias() = a * b;
    const auto stop = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double>(stop - start).count());
  }
  // Keep the product observable so the compiler cannot drop it.
  volatile float sink = c(0, 0);
  (void)sink;
  return 2.0 * n * n * static_cast<double>(n) / best * 1e-9;
}

}  // namespace cn3d::bench
