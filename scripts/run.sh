#!/usr/bin/env bash
# The main job: builds the CLI and runs detection on the built-in default input (a procedural
# 64-beam LiDAR scene) with the shipped trained KITTI Car model, models/kitti-car-small.safetensors
# (docs/training.md). Only the result goes to stdout (JSON); set-up and build output go to stderr.
# Extra arguments go to `detect`, e.g. `scripts/run.sh --points frame.bin --bev bev.png` or
# `--model my-converted-model.safetensors`; relative paths in them are the caller's, since only
# the set-up and build run in the repository.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

(
  cd "$root"
  scripts/install-deps.sh
  cmake --preset release >/dev/null
  cmake --build --preset release -j "$(nproc)" --target centernet3d >&2
)
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$root/build/release/pocl-cache}"
cli=$root/build/release/host/centernet3d

if [[ " $* " == *" --model "* ]]; then
  exec "$cli" detect "$@"
fi
exec "$cli" detect --model "$root/models/kitti-car-small.safetensors" "$@"
