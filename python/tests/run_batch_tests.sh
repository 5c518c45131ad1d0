#!/usr/bin/env bash
# ctest's entry to python/tests/test_rosbag.py and test_batch.py: pytest in build/py-ros-venv
# (python/setup-batch-env.sh, which installs the package there) with the centernet3d executable
# of this build as $CN3D_CLI. CN3D_PYTHONPATH, if set, goes first on PYTHONPATH (a source tree
# with a freshly built _core module, while developing).
# usage: run_batch_tests.sh CLI TEST_FILE [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=build/py-ros-venv
[[ -n ${CN3D_PYTHONPATH:-} ]] && export PYTHONPATH=$CN3D_PYTHONPATH${PYTHONPATH:+:$PYTHONPATH}
if ! "$venv/bin/python" -c 'import centernet3d, rosbags, ray' 2>/dev/null; then
  echo "skip: $venv lacks centernet3d, rosbags or ray (run python/setup-batch-env.sh)"
  exit 77
fi
export CN3D_CLI=$1
test_file=$2
shift 2
# Not from python/: pytest must import the installed package (with its compiled module).
exec "$venv/bin/python" -m pytest -q -p no:cacheprovider "python/tests/$test_file" "$@"
