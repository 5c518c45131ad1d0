#!/usr/bin/env bash
# The whole detector on one frame (`centernet3d bench`), with the SGEMM ceiling and the FMA peak
# measured just before and after it, and the lower bounds they imply for the network's FLOPs.
# usage: bench/detector_bench.sh MODEL POINTS [FRAMES] [GFLOP]   (from the repository root;
# GFLOP defaults to 317, the KITTI Car network of spec §7)
set -euo pipefail
model=$1 points=$2 frames=${3:-5} gflop=${4:-317}
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$PWD/build/release/pocl-cache}"
ceilings_before=$(build/release/bench/sgemm_ceiling)
build/release/host/centernet3d bench --model "$model" --points "$points" --frames "$frames" --warmup 1
ceilings_after=$(build/release/bench/sgemm_ceiling)
field() { awk -v key="$1" '$1 == key {print $2}' <<<"$2"; }
before=$(field eigen_sgemm_gflops "$ceilings_before") after=$(field eigen_sgemm_gflops "$ceilings_after")
peak_before=$(field fma_peak_gflops "$ceilings_before") peak_after=$(field fma_peak_gflops "$ceilings_after")
echo "SGEMM ceiling before / after: $before / $after GFLOP/s (Eigen, $(nproc) cores)"
echo "FMA peak before / after: $peak_before / $peak_after GFLOP/s"
awk -v g="$gflop" -v a="$before" -v b="$after" -v p="$peak_before" -v q="$peak_after" 'BEGIN {
  c = (a > b ? a : b); f = (p > q ? p : q)
  printf "lower bound for %.0f GFLOP at the ceiling: %.0f ms, at the FMA peak: %.0f ms\n", g, 1000 * g / c, 1000 * g / f }'
