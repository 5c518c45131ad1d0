#!/usr/bin/env bash
# The main job: builds the CLI and runs it on the built-in default input (a procedural LiDAR
# scene). Extra arguments go to the command, e.g. `scripts/run.sh --device gpu`.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target centernet3d
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$PWD/build/release/pocl-cache}"
build/release/host/centernet3d voxelize "$@"
