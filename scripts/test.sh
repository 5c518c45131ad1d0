#!/usr/bin/env bash
# Builds everything (library, CLI, tests, benchmarks) and runs the whole test suite on the
# OpenCL device that CN3D_DEVICE selects (default: first GPU, else first CPU, i.e. PoCL).
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
# The Python package (pip install . into build/py-venv) for ctest's python_bindings.
python/setup-venv.sh
# rosbags, Ray Data and the package in build/py-ros-venv for ctest's python_rosbag and
# python_batch (docs/rosbag.md, docs/batch.md).
python/setup-batch-env.sh
echo "== OpenCL device used by the tests =="
build/release/host/centernet3d devices | grep -E '^(selected|[0-9]+:[0-9]+ )'
ctest --preset release -j "$(nproc)" "$@"
