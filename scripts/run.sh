#!/usr/bin/env bash
# The main job: builds the CLI and runs detection on the built-in default input (a procedural
# 64-beam LiDAR scene) with the KITTI Car model of the training code. No trained CenterNet3D
# checkpoint is published, so the default model has RANDOM WEIGHTS (made once, seeded): the
# boxes show the pipeline working, not real detections. Extra arguments go to `detect`, e.g.
# `scripts/run.sh --points frame.bin --bev bev.png` or `--model my-converted-model.safetensors`.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target centernet3d
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$PWD/build/release/pocl-cache}"
cli=build/release/host/centernet3d

model=build/release/models/kitti-car-code-random-seed0.safetensors
if [[ ! -f "$model" ]]; then
  mkdir -p "$(dirname "$model")"
  "$cli" random-model --config models/kitti-car-code.json --seed 0 --output "$model"
fi
echo "note: the default model has random weights (no trained checkpoint is published)" >&2
if [[ " $* " == *" --model "* ]]; then
  exec "$cli" detect "$@"
fi
exec "$cli" detect --model "$model" "$@"
