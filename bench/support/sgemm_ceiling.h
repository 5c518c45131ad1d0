// The speed ceiling every kernel benchmark reports against: Eigen's float GEMM on this machine,
// measured in the same run with the same thread count as the OpenCL device uses, so ratios stay
// meaningful on shared, noisy machines.
#pragma once

namespace cn3d::bench {

// Threads the OpenCL CPU device runs on: $POCL_MAX_PTHREAD_COUNT if set, else every hardware
// thread (PoCL's own default).
int device_thread_count();

// GFLOP/s (2 * M * N * K per product) of Eigen's SGEMM on square n x n matrices, best of a few
// repetitions, with `threads` threads.
double eigen_sgemm_gflops(int threads, int n = 1024);

}  // namespace cn3d::bench
