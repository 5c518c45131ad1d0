#!/usr/bin/env bash
# `centernet3d detect`, `synth` and `eval` from the command line on the tiny model: output is
# valid JSON with the documented fields, bit-identical across two processes; KITTI output,
# labels and eval run on a synthetic frame; every bad input is a clear error line and a non-zero
# exit, never a crash. usage: cli_detect_test.sh CENTERNET3D_BINARY (from the repository root)
set -euo pipefail
bin=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$bin" random-model --config models/tiny-test.json --seed 3 --output "$tmp/m.safetensors" >/dev/null
mkdir -p "$tmp/frames" "$tmp/labels" "$tmp/calib"
"$bin" synth --seed 5 --output "$tmp/frames/000005.bin" --labels "$tmp/labels/000005.txt" \
  --calib "$tmp/calib/000005.txt" >/dev/null
[[ -s "$tmp/labels/000005.txt" ]] || { echo "FAIL: synth wrote no labels"; exit 1; }
# --features 5: the same points with a time lag of 0 appended (5-feature configs, nuScenes).
"$bin" synth --seed 5 --features 5 --output "$tmp/five.bin" >/dev/null
python3 - "$tmp/frames/000005.bin" "$tmp/five.bin" <<'PY'
import sys
four, five = (open(p, "rb").read() for p in sys.argv[1:3])
n = len(four) // 16
assert n > 0 and len(four) == 16 * n and len(five) == 20 * n, (len(four), len(five))
for i in range(n):  # the first 4 features bit for bit, then a time lag of exactly 0.0
    assert five[20 * i:20 * i + 16] == four[16 * i:16 * i + 16], f"point {i} differs"
    assert five[20 * i + 16:20 * i + 20] == bytes(4), f"point {i}: time lag is not 0"
PY

# JSON output: documented fields, and the same bytes from two processes (timings aside), the
# second running the head in strips of 4 rows (another memory plan, the same results).
"$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames/000005.bin" >"$tmp/a.json" 2>/dev/null
"$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames/000005.bin" --head-strip-rows 4 \
  >"$tmp/b.json" 2>/dev/null
python3 - "$tmp/a.json" "$tmp/b.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
assert a["frame"] == "000005", a["frame"]
assert a["boxes"], "no boxes (tiny random model should give some)"
for box in a["boxes"]:
    assert list(box)[:9] == ["class", "score", "x", "y", "z", "l", "w", "h", "yaw"], list(box)
scores = [box["score"] for box in a["boxes"]]
assert scores == sorted(scores, reverse=True), "boxes not sorted by score"
assert set(a["timing_ms"]) >= {"voxelize", "sparse_encoder", "backbone", "head", "decode", "total"}
assert a["boxes"] == b["boxes"], "two processes gave different boxes"
PY

# KITTI result files for a folder, then the evaluator on them.
"$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames" --format kitti \
  --calib "$tmp/calib" --image-size 1242,375 --output "$tmp/results" --bev "$tmp/bev" 2>/dev/null
[[ -f "$tmp/results/000005.txt" && -s "$tmp/bev/000005.png" ]] || { echo "FAIL: no kitti/bev output"; exit 1; }
awk 'NF != 16 { print "FAIL: result line with " NF " columns"; exit 1 }' "$tmp/results/000005.txt"
"$bin" eval --labels "$tmp/labels" --detections "$tmp/results" --output "$tmp/eval.json" >/dev/null
[[ -s "$tmp/eval.json" ]] || { echo "FAIL: eval wrote nothing"; exit 1; }

# Dump: a safetensors file holding every documented tensor.
"$bin" detect --model "$tmp/m.safetensors" --dump "$tmp/d.safetensors" >/dev/null 2>&1
python3 - "$tmp/d.safetensors" <<'PY'
import json, struct, sys
data = open(sys.argv[1], "rb").read()
header = json.loads(data[8:8 + struct.unpack("<Q", data[:8])[0]])
names = set(header) - {"__metadata__"}
want = {"voxel_features", "voxel_coords", "bev", "backbone", "center", "corner", "xy", "z",
        "dim", "dir", "confidence"}
assert want <= names, f"missing {want - names}"
assert header["bev"]["shape"][0] == 128 and header["backbone"]["shape"][0] == 128, header["bev"]
PY

expect_error() {  # expect_error FRAGMENT COMMAND...: non-zero exit without a crash, fragment on stderr
  local fragment=$1
  shift
  local status=0
  "$@" >"$tmp/out" 2>"$tmp/err" || status=$?
  [[ $status -ne 0 ]] || { echo "FAIL: succeeded: $*"; exit 1; }
  [[ $status -lt 128 ]] || { echo "FAIL: crashed ($status): $*"; cat "$tmp/err"; exit 1; }
  grep -qF -- "$fragment" "$tmp/err" || { echo "FAIL: expected '$fragment':"; cat "$tmp/err"; exit 1; }
}
expect_error "missing required option --model" "$bin" detect
expect_error "not a regular file" "$bin" detect --model "$tmp/frames"

# Limits that are warnings, not errors: NaN/Inf points dropped and counted; the voxel cap (the
# tiny model holds 4000 voxels, the synthetic scene needs more) with the count of points lost.
python3 - "$tmp/frames/000005.bin" "$tmp/nan.bin" <<'PY'
import struct, sys
data = bytearray(open(sys.argv[1], "rb").read())
for i in range(7):                       # x of the first 7 points: NaN; z of the 8th: +Inf
    struct.pack_into("<f", data, 16 * i, float("nan"))
struct.pack_into("<f", data, 16 * 7 + 8, float("inf"))
open(sys.argv[2], "wb").write(data)
PY
"$bin" detect --model "$tmp/m.safetensors" --points "$tmp/nan.bin" >/dev/null 2>"$tmp/warn"
grep -q "warning: nan: 8 points with NaN/Inf values dropped" "$tmp/warn" || { echo "FAIL: NaN warning:"; cat "$tmp/warn"; exit 1; }
grep -Eq "warning: nan: voxel cap of 4000 reached; [0-9]+ points dropped" "$tmp/warn" || { echo "FAIL: voxel cap warning:"; cat "$tmp/warn"; exit 1; }
expect_error "no such file" "$bin" detect --model "$tmp/none.safetensors"
expect_error "no such file" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/none.bin"
head -c 21 "$tmp/frames/000005.bin" >"$tmp/odd.bin"
expect_error "not a multiple of the 16-byte" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/odd.bin"
: >"$tmp/empty.bin"
expect_error "is empty" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/empty.bin"
mkdir -p "$tmp/nobin"
expect_error "holds no .bin files" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/nobin"
expect_error "--format kitti needs --calib" "$bin" detect --model "$tmp/m.safetensors" --format kitti
expect_error "--head-strip-rows must be an integer in 0.." "$bin" detect --model "$tmp/m.safetensors" --head-strip-rows -2
expect_error "--format must be json or kitti" "$bin" detect --model "$tmp/m.safetensors" --format xml
expect_error "no OpenCL device matches 'no-such-gpu'" "$bin" detect --model "$tmp/m.safetensors" --device no-such-gpu
expect_error "--top-k must be an integer" "$bin" detect --model "$tmp/m.safetensors" --top-k 0
expect_error "--threshold must be a finite number" "$bin" detect --model "$tmp/m.safetensors" --threshold abc
expect_error "--threshold must be a finite number" "$bin" detect --model "$tmp/m.safetensors" --threshold inf
expect_error "--format kitti on a folder needs --output" "$bin" detect --model "$tmp/m.safetensors" \
  --points "$tmp/frames" --format kitti --calib "$tmp/calib" --image-size 1242,375
expect_error "--dump takes a single frame" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames" --dump "$tmp/x.safetensors"
# A folder with an unreadable frame: that frame is named and skipped, the others are still
# written, and the exit status says something failed.
cp "$tmp/frames/000005.bin" "$tmp/frames/000006.bin"
expect_error "calib file $tmp/calib/000006.txt: cannot be opened" "$bin" detect --model "$tmp/m.safetensors" \
  --points "$tmp/frames" --format kitti --calib "$tmp/calib" --image-size 1242,375 --output "$tmp/partial"
grep -qF "error: 1 of 2 frames could not be read or detected" "$tmp/err" || { echo "FAIL: no failed-frame count:"; cat "$tmp/err"; exit 1; }
[[ -f "$tmp/partial/000005.txt" && ! -e "$tmp/partial/000006.txt" ]] || { echo "FAIL: good frame not written after a bad one"; exit 1; }
rm "$tmp/frames/000006.bin"
head -c 21 "$tmp/frames/000005.bin" >"$tmp/frames/000004.bin"
expect_error "error: frame 000004: point file" "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames" \
  --output "$tmp/partial-json"
[[ -s "$tmp/partial-json/000005.json" && ! -e "$tmp/partial-json/000004.json" ]] || { echo "FAIL: json folder after a bad frame"; exit 1; }
rm "$tmp/frames/000004.bin"
# The same for a frame missing from an --image-size file.
cp "$tmp/frames/000005.bin" "$tmp/frames/000004.bin" && cp "$tmp/calib/000005.txt" "$tmp/calib/000004.txt"
echo "000005 1242 375" >"$tmp/sizes.txt"
expect_error "error: frame 000004: no image size for frame 000004" "$bin" detect --model "$tmp/m.safetensors" \
  --points "$tmp/frames" --format kitti --calib "$tmp/calib" --image-size "$tmp/sizes.txt" --output "$tmp/partial-sizes"
[[ -f "$tmp/partial-sizes/000005.txt" && ! -e "$tmp/partial-sizes/000004.txt" ]] || { echo "FAIL: kitti folder after a frame without a size"; exit 1; }
# JSON output reads no calibration: a frame without a calib file is still done.
rm "$tmp/calib/000004.txt"
"$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames" --calib "$tmp/calib" >/dev/null 2>"$tmp/err" ||
  { echo "FAIL: json folder refused a frame for a calib file it does not read:"; cat "$tmp/err"; exit 1; }
rm "$tmp/frames/000004.bin"
: >"$tmp/empty-sizes.txt"
expect_error "--image-size file $tmp/empty-sizes.txt lists no frames" "$bin" detect --model "$tmp/m.safetensors" \
  --format kitti --calib "$tmp/calib/000005.txt" --image-size "$tmp/empty-sizes.txt"
# A frame the detector refuses (4,000 isolated voxels at odd coordinates fan out to 32,000
# sparse sites after the first stride, over the planned 4 x max_voxels): named and skipped, the
# Detector stays usable and the next frame is still done.
python3 - "$tmp/frames/000004.bin" <<'PY'
import struct, sys
with open(sys.argv[1], "wb") as f:
    for z in range(1, 40, 4):
        for y in range(1, 128, 4):
            for x in range(1, 128, 4):
                f.write(struct.pack("<4f", (x + 0.5) * 0.2, (y + 0.5) * 0.2 - 12.8, (z + 0.5) * 0.1 - 3.0, 0.5))
PY
expect_error "error: frame 000004: " "$bin" detect --model "$tmp/m.safetensors" --points "$tmp/frames" \
  --output "$tmp/partial-detect"
grep -qF "over the planned capacity" "$tmp/err" || { echo "FAIL: no capacity error:"; cat "$tmp/err"; exit 1; }
[[ -s "$tmp/partial-detect/000005.json" && ! -e "$tmp/partial-detect/000004.json" ]] || { echo "FAIL: json folder after a refused frame"; exit 1; }
rm "$tmp/frames/000004.bin"
# eval: a mistyped folder must not score everything 0; malformed files name file:line.
expect_error "detection folder $tmp/nope does not exist" "$bin" eval --labels "$tmp/labels" --detections "$tmp/nope"
expect_error "label folder $tmp/nope does not exist" "$bin" eval --labels "$tmp/nope" --detections "$tmp/results"
expect_error "unknown class 'Bogus'" "$bin" eval --labels "$tmp/labels" --detections "$tmp/results" --classes Car,Bogus
mkdir -p "$tmp/baddet" && echo "Car 0 0 0 1 2 3" >"$tmp/baddet/000005.txt"
expect_error "$tmp/baddet/000005.txt:1: expected 15 (label) or 16 (detection) columns, got 7" \
  "$bin" eval --labels "$tmp/labels" --detections "$tmp/baddet"
expect_error "unknown option '--bogus'" "$bin" detect --model "$tmp/m.safetensors" --bogus 1
expect_error "unknown command 'detekt'" "$bin" detekt
expect_error "--features must be an integer in 4..5" "$bin" synth --features 3 --output "$tmp/x.bin"
expect_error "--view must be camera or full" "$bin" synth --view side --output "$tmp/x.bin"
expect_error "--scene must be street or legacy" "$bin" synth --scene city --output "$tmp/x.bin"
expect_error "--view does not apply to --scene legacy" "$bin" synth --scene legacy --view full --output "$tmp/x.bin"
# The full 360-degree scan holds far more points than the camera's view of the same seed.
"$bin" synth --seed 5 --view full --output "$tmp/full.bin" >/dev/null
[[ $(stat -c %s "$tmp/full.bin") -gt $((4 * $(stat -c %s "$tmp/frames/000005.bin"))) ]] || {
  echo "FAIL: synth --view full is not a full scan"; exit 1; }
echo "detect CLI test passed"
