#!/usr/bin/env bash
# The whole detector on one frame (`centernet3d bench`), with the SGEMM ceiling measured just
# before and after it, and the lower bound the ceiling implies for the network's FLOPs.
# usage: bench/detector_bench.sh MODEL POINTS [FRAMES] [GFLOP]   (from the repository root;
# GFLOP defaults to 317, the KITTI Car network of spec §7)
set -euo pipefail
model=$1 points=$2 frames=${3:-5} gflop=${4:-317}
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$PWD/build/release/pocl-cache}"
before=$(build/release/bench/sgemm_ceiling | awk '{print $2}')
build/release/host/centernet3d bench --model "$model" --points "$points" --frames "$frames" --warmup 1
after=$(build/release/bench/sgemm_ceiling | awk '{print $2}')
echo "SGEMM ceiling before / after: $before / $after GFLOP/s (Eigen, $(nproc) cores)"
awk -v g="$gflop" -v a="$before" -v b="$after" 'BEGIN {
  c = (a > b ? a : b); printf "lower bound for %.0f GFLOP at the ceiling: %.0f ms\n", g, 1000 * g / c }'
