// The CPU's real floating-point peak: a register-resident loop of independent fused
// multiply-adds at the widest vector width this build targets (AVX-512, else AVX2 + FMA), one
// loop per thread. Kernel and detector benchmarks report their GFLOP/s as a share of it beside
// the Eigen SGEMM ceiling (issue 16): SGEMM says how close an op is to what a tuned library gets,
// the peak says how close it is to what the silicon can do.
#pragma once

namespace cn3d::bench {

// GFLOP/s (2 per lane per FMA) of `threads` threads each running the FMA loop, best of a few
// repetitions. The vector width the loop used is in fma_peak_lanes().
double fma_peak_gflops(int threads);
int fma_peak_lanes();

}  // namespace cn3d::bench
