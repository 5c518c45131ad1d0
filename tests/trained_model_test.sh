#!/usr/bin/env bash
# The shipped trained model still detects: on fixed procedural scenes and on the real KITTI
# validation frames (tools/train/split.json), `centernet3d detect` + `centernet3d eval` must
# reach the AP recorded in models/<model>.accuracy.json (measured when the model was trained,
# docs/training.md) minus that file's stated margin. A runtime change that breaks the trained
# model fails here. No PyTorch involved.
# usage: trained_model_test.sh CENTERNET3D_BINARY MODEL.safetensors (from the repository root)
set -euo pipefail
bin=$1
model=$2
accuracy=${model%.safetensors}.accuracy.json
[[ -f "$model" ]] || { echo "FAIL: no model file $model"; exit 1; }
[[ -f "$accuracy" ]] || { echo "FAIL: no accuracy record $accuracy"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

read_field() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])' "$accuracy" "$1"; }
first=$(read_field synth_first_seed)
count=$(read_field synth_scenes)

# check NAME AP_JSON: every recorded AP of NAME (class Car) against the measured one.
check() {
  python3 - "$accuracy" "$1" "$2" <<'PY'
import json, sys
record, name, measured = json.load(open(sys.argv[1])), sys.argv[2], json.load(open(sys.argv[3]))
car = measured["classes"]["Car"]
margin = record["margin_ap"]
bad = 0
for key, want in record[name].items():
    # loose.bev.moderate: the devkit's AP_R40; loose.bev.moderate.by_recall: ap_r40_by_recall
    threshold_set, metric, difficulty, *by_recall = key.split(".")
    field = "ap_r40_by_recall" if by_recall == ["by_recall"] else "ap_r40"
    got = car[threshold_set][metric][field][["easy", "moderate", "hard"].index(difficulty)]
    ok = got >= want - margin
    bad += not ok
    print(f"{'ok  ' if ok else 'FAIL'} {name} {key} {field} {got:.2f} (recorded {want:.2f}, margin {margin})")
sys.exit(1 if bad else 0)
PY
}

# measure NAME POINTS CALIB IMAGE_SIZE LABELS FRAMES: detect (KITTI results) + eval into
# $tmp/NAME/ap.json, then check it against the record's NAME entry.
measure() {
  mkdir -p "$tmp/$1/results"
  "$bin" detect --model "$model" --points "$2" --format kitti --calib "$3" --image-size "$4" \
    --output "$tmp/$1/results" --threshold 0.05 >/dev/null
  "$bin" eval --labels "$5" --detections "$tmp/$1/results" --frames "$6" --classes Car \
    --output "$tmp/$1/ap.json" >/dev/null
  check "$1" "$tmp/$1/ap.json"
}

mkdir -p "$tmp/synth/points" "$tmp/synth/labels" "$tmp/synth/calib"
ids=()
for ((s = first; s < first + count; s++)); do
  id=$(printf '%06d' "$s")
  ids+=("$id")
  "$bin" synth --seed "$s" --output "$tmp/synth/points/$id.bin" --labels "$tmp/synth/labels/$id.txt" \
    --calib "$tmp/synth/calib/$id.txt" >/dev/null
done
status=0
measure procedural "$tmp/synth/points" "$tmp/synth/calib" 1242,375 "$tmp/synth/labels" \
  "$(IFS=,; echo "${ids[*]}")" || status=1

# The committed training checkpoint (v7's, the last one committed: later models ship as model
# files only, which tools/train/train.py --init reads as checkpoints) converts into exactly the
# model file made from it: the SHA-256 of the converted tensors (name, dtype, shape, bytes, in
# name order) and config must be the one recorded beside the checkpoint. It converts with the
# config it was trained with, kept beside it (decode.xy_offset "unit": the shipped config moved
# to "centred" with v12, docs/training.md).
checkpoint=models/checkpoints/kitti-car-small-v7-iter1500.pth
recorded=${checkpoint%.pth}.sha256
trained_config=${checkpoint%.pth}.json
py=""
for p in python3 /usr/bin/python3; do "$p" -c 'import numpy' 2>/dev/null && { py=$p; break; }; done
if [[ -z "$py" ]]; then
  echo "skip: checkpoint conversion: no python3 with numpy"
elif [[ ! -f "$checkpoint" || ! -f "$recorded" || ! -f "$trained_config" ]]; then
  echo "FAIL: $checkpoint, its digest $recorded or its config $trained_config is missing"
  status=1
else
  "$py" tools/convert_checkpoint.py "$checkpoint" "$tmp/converted.safetensors" \
    --config "$trained_config" >/dev/null
  "$py" - "$tmp/converted.safetensors" "$recorded" <<'PY' || status=1
import hashlib, sys
sys.path.insert(0, "tools/reference")
import safetensors_np
tensors, meta = safetensors_np.read(sys.argv[1])
digest = hashlib.sha256()
for name in sorted(tensors):
    a = tensors[name]
    digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
    digest.update(a.tobytes())
digest.update(meta["centernet3d.config"].encode())
want = open(sys.argv[2]).read().split()[0]
same = digest.hexdigest() == want
print(("ok  " if same else "FAIL") + f" the checkpoint converts into the model recorded in {sys.argv[2]} "
      f"({len(tensors)} tensors, {digest.hexdigest()[:16]})")
sys.exit(0 if same else 1)
PY
fi

kitti=${CN3D_SHARED_DIR:-../shared}/data/kitti/training
if [[ ! -d "$kitti/velodyne_reduced" ]]; then
  echo "skip: real validation frames: $kitti not found (set CN3D_SHARED_DIR)"
else
  mkdir -p "$tmp/val/points"
  val=$(python3 -c 'import json; print(",".join(json.load(open("tools/train/split.json"))["val"]))')
  for id in ${val//,/ }; do ln -s "$(cd "$kitti" && pwd)/velodyne_reduced/$id.bin" "$tmp/val/points/$id.bin"; done
  measure kitti_val "$tmp/val/points" "$kitti/calib" "$kitti/image_sizes.txt" "$kitti/label_2" "$val" || status=1
fi
exit $status
