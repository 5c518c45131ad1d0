#!/usr/bin/env bash
# The kernels under Oclgrind, the OpenCL simulator, with its checks on (docs/oclgrind.md):
# out-of-bounds accesses, data races within and across work-groups, barrier divergence, API
# misuse, and uninitialised values where its plugin can run the kernel; on the kernel suites'
# small cases, then a whole tiny-model detection whose boxes must equal PoCL's. Oclgrind reports itself as a GPU, so the ops take
# their GPU tunables there; the suites also run every other tunable variant explicitly. Any
# Oclgrind report, failed test or differing box fails the run.
#   scripts/test-oclgrind.sh            # builds build/release (preset), as scripts/test.sh
#   BUILD_DIR=build/mine scripts/test-oclgrind.sh   # another build directory (configured here)
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
targets=(centernet3d conv2d_test conv_transpose2d_test deform_conv2d_test head_test
         kswarp_peaks_test sparse_conv_test sparse_encoder_test voxelize_test)
build=${BUILD_DIR:-build/release}
if [[ $build == build/release ]]; then
  cmake --preset release >/dev/null
else
  cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DCN3D_WERROR=ON >/dev/null
fi
cmake --build "$build" -j "$(nproc)" --target "${targets[@]}"
export POCL_CACHE_DIR="$PWD/$build/pocl-cache"
unset CN3D_DEVICE  # under the wrapper Oclgrind is the only device; PoCL's run takes the default
logs="$build/oclgrind"
rm -rf "$logs"
mkdir -p "$logs"

# Every run: races within and across work-groups, API misuse, and what Oclgrind always checks
# (out-of-bounds accesses, barrier divergence). --uninitialized where Oclgrind 21.10's plugin
# can run the kernels (docs/oclgrind.md says where it cannot, and why).
checks=(--data-races --check-api)
limit=${OCLGRIND_RUN_LIMIT:-900}  # seconds per run: a stuck simulation fails instead of hanging CI
uninitialized=--uninitialized
failed=0
# run NAME [--uninitialized] -- COMMAND...: COMMAND under Oclgrind; its stdout goes to
# $logs/NAME.out, its stderr to NAME.err, Oclgrind's reports to NAME.oclgrind. A non-zero exit
# or any report fails it.
# cpu_now: the CPU seconds of this shell's finished children, in $cpu (`times`, no subshell).
cpu_now() {
  times >"$logs/.times"
  cpu=$(awk 'NR == 2 { split($1, u, /[ms]/); split($2, s, /[ms]/);
                       printf "%.0f", u[1] * 60 + u[2] + s[1] * 60 + s[2] }' "$logs/.times")
}
run() {
  local name=$1 start=$SECONDS extra=() cpu0
  shift
  [[ $1 == "$uninitialized" ]] && { extra=("$1"); shift; }
  [[ $1 == -- ]] && shift
  cpu_now
  cpu0=$cpu
  local status=0
  timeout "$limit" oclgrind "${checks[@]}" "${extra[@]}" --log "$logs/$name.oclgrind" "$@" \
    >"$logs/$name.out" 2>"$logs/$name.err" || status=$?
  [[ $status -eq 124 ]] && echo "$name: over the ${limit} s limit (OCLGRIND_RUN_LIMIT)" >>"$logs/$name.err"
  cpu_now
  local took="$((SECONDS - start)) s, CPU $((cpu - cpu0)) s"
  if [[ $status -eq 0 && ! -s "$logs/$name.oclgrind" ]]; then
    echo "ok   $name ${extra[*]} ($took)"
  else
    failed=$((failed + 1))
    echo "FAIL $name ($took): exit $status, $(grep -c '^[A-Z]' "$logs/$name.oclgrind" 2>/dev/null) reports"
    tail -n 30 "$logs/$name.out" "$logs/$name.err"
    head -n 40 "$logs/$name.oclgrind" 2>/dev/null || true
  fi
}

# The kernel suites' small cases (docs/oclgrind.md lists what each reaches).
suite() {  # suite BINARY FILTER [--uninitialized]
  run "$1" "${@:3}" -- "$build/tests/$1" --gtest_filter="$2" --gtest_brief=1
}
suite voxelize_test 'Voxelize.RandomCloudsMatchReference:Voxelize.FivePointFeatures:Voxelize.EmptyCloudGivesNoVoxels' "$uninitialized"
suite sparse_conv_test 'SparseConv.OtherLeakySlope:SparseConv.MatchesReferenceWithOtherTilings' "$uninitialized"
suite conv_transpose2d_test 'ConvTranspose2d.OddSizesEveryEpilogue:ConvTranspose2d.TinyAndOtherTiles' "$uninitialized"
run conv_transpose2d_test_float16 -- "$build/tests/conv_transpose2d_test" \
  --gtest_filter='ConvTranspose2d.AccumulatorWidthsAgreeExactly' --gtest_brief=1  # as deform's
suite deform_conv2d_test 'Tunables/*:DeformConv2d.DeterministicAcrossRuns:-Tunables/*16' "$uninitialized"
# The float16-accumulator variants (here and for the transposed conv above) without
# --uninitialized: the plugin crashes or reports on their float16 halves (docs/oclgrind.md,
# "Left out").
run deform_conv2d_test_float16 -- "$build/tests/deform_conv2d_test" \
  --gtest_filter='Tunables/*16:DeformConv2d.AccumulatorWidthsAgreeExactly' --gtest_brief=1
suite conv2d_test 'Conv2d.TinyMapsNarrowerThanTheTile:Conv2d.DeviceDefaults:Conv2d.EveryTileShape:Conv2d.WinogradChunksWideConvs:Conv2d.WinogradBandsAgreeExactly'
suite head_test 'Head.SplitC1AndC3:Head.MergeC1AndC3:Head.CentredOffsets:Head.RowStripsAreBitIdenticalToOneWholeMapRun'
suite kswarp_peaks_test 'KSWarpPeaks.SmallBoxesStayInsideTheMap:KSWarpPeaks.PlateausFollowTheEqualityRule:KSWarpPeaks.TopKIsDeterministicAndOrdered:KSWarpPeaks.ThresholdIsStrictAndOverridable'

# A whole detection: tests/data/oclgrind-tiny.json (models/tiny-test.json on a quarter of its
# ground area with 32-channel backbone and heads, so that Oclgrind gets through it; random
# weights, seed 3) on every 4th point of a synthetic street inside its range, the boxes
# against PoCL's (tests/compare_detections.py: the same boxes in the same order, scores within
# 1e-4, metres within 1e-3, yaw within 1e-3 rad). The threshold keeps the boxes whose scores
# stand apart, so float-level differences cannot reorder them.
cli=$build/host/centernet3d
scene=$logs/scene
mkdir -p "$scene"
"$cli" random-model --config tests/data/oclgrind-tiny.json --seed 3 \
  --output "$scene/model.safetensors" >/dev/null
"$cli" synth --seed 5 --output "$scene/street.bin" >/dev/null
python=$(for p in python3 /usr/bin/python3; do $p -c 'import numpy' 2>/dev/null && echo $p && break; done)
$python - "$scene/street.bin" "$scene/small.bin" <<'PY'
import sys
import numpy as np
points = np.fromfile(sys.argv[1], dtype="<f4").reshape(-1, 4)
inside = (points[:, 0] > 0) & (points[:, 0] < 12.8) & (np.abs(points[:, 1]) < 6.4)
points[inside][::4].tofile(sys.argv[2])
PY
detect=(detect --model "$scene/model.safetensors" --points "$scene/small.bin" --threshold 0.15)
"$cli" "${detect[@]}" >"$scene/pocl.json" 2>/dev/null
run detect -- "$cli" "${detect[@]}"
if ! $python tests/compare_detections.py "$logs/detect.out" "$scene/pocl.json"; then
  failed=$((failed + 1))
  echo "FAIL detect: Oclgrind's boxes differ from PoCL's"
fi

cpu_now
echo "oclgrind: $failed failed (logs in $logs), $SECONDS s, CPU $cpu s"
[[ $failed -eq 0 ]]
