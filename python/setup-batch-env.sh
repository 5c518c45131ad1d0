#!/usr/bin/env bash
# Creates build/py-ros-venv, the virtual environment of centernet3d.rosbag and centernet3d.batch
# and their tests: Debian's python3 and python3-venv, the pinned PyPI packages of
# python/requirements-batch.txt (rosbags, Ray Data with pandas and pyarrow, NumPy, pytest), and
# this repository's package itself through python/setup-venv.sh (`pip install .`: the compiled
# module and the Python files as they are now, so run it again after changing them). Its own
# venv, not build/py-venv: Ray Data needs a newer NumPy than Debian's, which that one uses.
# On a fresh machine the PyPI part takes about 30 s and 650 MB (Ray's wheel is 81 MB) and is a
# no-op afterwards; the package build shares build/py-wheel/ with build/py-venv's, so it only
# relinks what the first build made.
# Everything it prints goes to stderr.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh python3 python3-venv
venv=build/py-ros-venv
[[ -x $venv/bin/python ]] || /usr/bin/python3 -m venv "$venv"
if ! cmp -s python/requirements-batch.txt "$venv/requirements-batch.txt"; then
  echo "installing python/requirements-batch.txt into $venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check -r python/requirements-batch.txt >&2
  cp python/requirements-batch.txt "$venv/requirements-batch.txt"
fi
python/setup-venv.sh "$venv"
