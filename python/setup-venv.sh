#!/usr/bin/env bash
# usage: python/setup-venv.sh [VENV]
# Builds the Python package centernet3d (pip install . through scikit-build-core) and installs it
# into the virtual environment VENV, default build/py-venv: the environment of its pytest suite
# (python/tests/test_detector.py, test_points.py; ctest's python_bindings). A missing VENV is
# made with Debian's /usr/bin/python3 (what a fresh Debian 12 machine has; a pyenv python3
# earlier on PATH is passed over) and --system-site-packages, so Debian's python3-numpy and
# python3-pytest serve it; only scikit-build-core comes from PyPI (Debian 12 does not package
# it), pybind11 is Debian's pybind11-dev. The CMake build folder build/py-wheel/ is kept, so a
# rerun rebuilds only what changed. CMAKE_ARGS passes extra CMake options (e.g.
# -DCMAKE_CXX_COMPILER_LAUNCHER=ccache). Everything it prints goes to stderr.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
venv=${1:-build/py-venv}
[[ -x $venv/bin/python ]] || /usr/bin/python3 -m venv --system-site-packages "$venv" >&2
pip=("$venv/bin/python" -m pip -q --disable-pip-version-check)
"$venv/bin/python" -c 'import scikit_build_core' 2>/dev/null ||
  "${pip[@]}" install 'scikit-build-core==0.11.6' >&2
echo "building the centernet3d wheel (pip install .) into $venv" >&2
start=$SECONDS
"${pip[@]}" install --no-build-isolation --no-deps --config-settings=cmake.define.CN3D_WERROR=ON . >&2
echo "centernet3d installed into $venv in $((SECONDS - start)) s" >&2
