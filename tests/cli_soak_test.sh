#!/usr/bin/env bash
# `centernet3d soak`, short: the tiny model over the built-in synthetic scenes (and the real
# reduced KITTI frames when ../shared is there): exit 0 with memory and device buffers flat and
# no mismatches, and the same output digest from two processes. The 1000-frame runs are in
# docs/robustness.md. usage: cli_soak_test.sh CENTERNET3D_BINARY (from the repository root)
set -euo pipefail
bin=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$bin" random-model --config models/tiny-test.json --seed 3 --output "$tmp/m.safetensors" >/dev/null
frames=()
reduced=../shared/data/kitti/training/velodyne_reduced
if [[ -d $reduced ]]; then
  frames=(--points "$reduced")
else
  echo "note: $reduced not found (KITTI data absent): synthetic inputs only"
fi
for run in a b; do
  "$bin" soak --model "$tmp/m.safetensors" "${frames[@]}" --iterations 24 \
    --log "$tmp/$run.csv" >"$tmp/$run.out" 2>"$tmp/$run.err" || {
    echo "FAIL: soak run $run exited non-zero"; cat "$tmp/$run.out" "$tmp/$run.err"; exit 1; }
done
cat "$tmp/a.out"
grep -q "^results: 0 mismatches" "$tmp/a.out" || { echo "FAIL: mismatches"; exit 1; }
grep -q "(flat)" "$tmp/a.out" || { echo "FAIL: device buffers grew"; exit 1; }
digest_a=$(grep "^output digest:" "$tmp/a.out")
digest_b=$(grep "^output digest:" "$tmp/b.out")
[[ -n $digest_a && $digest_a == "$digest_b" ]] || {
  echo "FAIL: two processes gave different results: $digest_a / $digest_b"; exit 1; }
# The log has one row per frame (warm-up included) and the digest column agrees per input.
python3 - "$tmp/a.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert len(rows) >= 24, len(rows)
first = {}
for row in rows:
    assert first.setdefault(row["input"], row["digest"]) == row["digest"], row
assert {"synth-64-beams", "synth-32-beams", "synth-16-beams", "empty"} <= set(first), first
PY
# Bad input still gets one clear line and a non-zero exit.
if "$bin" soak --model "$tmp/m.safetensors" --iterations 0 2>"$tmp/err"; then
  echo "FAIL: --iterations 0 accepted"; exit 1; fi
grep -q "iterations" "$tmp/err" || { echo "FAIL: unclear error: $(cat "$tmp/err")"; exit 1; }
echo "cli_soak: ok"
