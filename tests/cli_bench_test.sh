#!/usr/bin/env bash
# `centernet3d bench`, short: the tiny model on the built-in scene prints every stage's timing
# and, with --profile, a per-kernel table whose launch counts are per frame (the warm-up runs are
# not counted) and whose device times are real (positive). usage: cli_bench_test.sh
# CENTERNET3D_BINARY (from the repository root)
set -euo pipefail
bin=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$bin" random-model --config models/tiny-test.json --seed 3 --output "$tmp/m.safetensors" >/dev/null
"$bin" bench --model "$tmp/m.safetensors" --frames 3 --warmup 2 --profile >"$tmp/out" 2>"$tmp/err" || {
  echo "FAIL: bench exited non-zero"; cat "$tmp/out" "$tmp/err"; exit 1; }
cat "$tmp/out"
for stage in voxelize voxel_features sparse_encoder backbone head decode total; do
  grep -qE "^$stage +[0-9.]+ +[0-9.]+ +[0-9.]+$" "$tmp/out" || { echo "FAIL: no $stage row"; exit 1; }
done
grep -q "^kernel device time per frame (profiled launches, 3 frames)" "$tmp/out" || {
  echo "FAIL: no kernel table"; exit 1; }
# One voxel feature encoding and one KSWarp+peak launch per frame, however many warm-up runs.
for kernel in voxel_mean_features kswarp_peaks; do
  row=$(grep -E "^$kernel " "$tmp/out") || { echo "FAIL: no $kernel row"; exit 1; }
  read -r _ ms launches _ <<<"$row"
  [[ $launches == 1 ]] || { echo "FAIL: $kernel: $launches launches per frame, not 1"; exit 1; }
  awk -v ms="$ms" 'BEGIN { exit !(ms > 0) }' || { echo "FAIL: $kernel: $ms ms"; exit 1; }
done
# The shares add up to the whole.
awk '/^kernel device time/ { on = 1; next } on && /%$/ { s += $4 } END { exit !(s > 99.5 && s < 100.5) }' \
  "$tmp/out" || { echo "FAIL: kernel shares do not add up to 100%"; exit 1; }
echo "ok"
