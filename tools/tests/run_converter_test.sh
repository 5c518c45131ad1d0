#!/usr/bin/env bash
# The checkpoint converter end to end: its Python tests (each bad input one clear error), then
# each fixture checkpoint converted, checked by the converter and loaded (validated tensor by
# tensor) by the C++ loader through `centernet3d model-info` (--check-with, and again here).
# usage: run_converter_test.sh CENTERNET3D_BINARY   (run from the repository root)
# Exit 77 (ctest: skipped) when no python3 with numpy is found (scripts/install-deps.sh
# installs python3-numpy).
set -euo pipefail
binary=$1
export PYTHONDONTWRITEBYTECODE=1

python=""
for candidate in "${CN3D_PYTHON:-}" python3 /usr/bin/python3; do
  if [[ -n "$candidate" ]] && command -v "$candidate" >/dev/null 2>&1 &&
    "$candidate" -c "import numpy" >/dev/null 2>&1; then
    python=$candidate
    break
  fi
done
if [[ -z "$python" ]]; then
  echo "skipped: no python3 with numpy (apt-get install python3-numpy)"
  exit 77
fi

"$python" -m unittest discover -s tools/tests -p 'test_*.py'

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for fixture in centernet3d_tiny centernet3d_tiny_legacy; do
  "$python" tools/convert_checkpoint.py "tools/tests/fixtures/$fixture.pth" "$tmp/$fixture.safetensors" \
    --config tools/tests/fixtures/centernet3d_tiny.json --check-with "$binary"
  "$binary" model-info --model "$tmp/$fixture.safetensors"
done
# The code-form config at its own widths: the converter refuses, or takes the checkpoint's widths
# when told to, and the runtime loads that file too.
if "$python" tools/convert_checkpoint.py tools/tests/fixtures/centernet3d_tiny.pth "$tmp/x.safetensors" \
  2>"$tmp/err"; then
  echo "FAIL: a checkpoint whose widths differ from the config converted"; exit 1
fi
grep -q "network differs from the config" "$tmp/err" || { cat "$tmp/err"; exit 1; }
"$python" tools/convert_checkpoint.py tools/tests/fixtures/centernet3d_tiny.pth "$tmp/taken.safetensors" \
  --network-from-checkpoint --check-with "$binary"

# The loader must reject a converted file with one tensor short (names it) and a truncated one.
"$python" - "$tmp/centernet3d_tiny.safetensors" "$tmp/short.safetensors" <<'PY'
import json, struct, sys
data = open(sys.argv[1], "rb").read()
(n,) = struct.unpack("<Q", data[:8])
header = json.loads(data[8:8 + n])
victim = "backbone.deblocks.0.1.weight"
begin, end = header.pop(victim)["data_offsets"]
body = data[8 + n:]
body = body[:begin] + body[end:]
for entry in header.values():
    if "data_offsets" in entry and entry["data_offsets"][0] >= end:
        entry["data_offsets"] = [o - (end - begin) for o in entry["data_offsets"]]
text = json.dumps(header).encode()
open(sys.argv[2], "wb").write(struct.pack("<Q", len(text)) + text + body)
PY
if "$binary" model-info --model "$tmp/short.safetensors" 2>"$tmp/err"; then
  echo "FAIL: a model with a missing tensor loaded"; exit 1
fi
grep -q "missing tensor 'backbone.deblocks.0.1.weight'" "$tmp/err" || { cat "$tmp/err"; exit 1; }
head -c 5000 "$tmp/centernet3d_tiny.safetensors" >"$tmp/cut.safetensors"
if "$binary" model-info --model "$tmp/cut.safetensors" 2>"$tmp/err"; then
  echo "FAIL: a truncated model loaded"; exit 1
fi
cat "$tmp/err"
echo "converter test passed"
