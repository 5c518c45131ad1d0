#!/usr/bin/env bash
# Sets up the Python environment of bench/compare_engines.py: ONNX Runtime and OpenVINO (CPU),
# from the Python package index, beside Debian's PyTorch (which exports the ONNX model).
#
#   bench/engines_setup.sh                 # venv at build/engines-venv
#   CN3D_ENGINES_VENV=/some/dir bench/engines_setup.sh
#
# What it installs:
#   - Debian (scripts/install-deps.sh): python3-torch, python3-numpy, python3-venv, python3-pip, the
#     same torch that tools/reference/setup.sh uses (spconv is not needed here: the comparison
#     covers only the dense part, after the BEV map).
#   - PyPI, into a virtual environment made with --system-site-packages (so it sees Debian's
#     torch and numpy): onnxruntime and openvino, pinned below. numpy is held at Debian's
#     version (a constraint), so that pip never installs a numpy that Debian's torch was not
#     built against.
# Nothing in scripts/test.sh or CI needs any of this.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${CN3D_ENGINES_VENV:-$ROOT/build/engines-venv}"
ORT_VERSION="${CN3D_ORT_VERSION:-1.32.0}"
OPENVINO_VERSION="${CN3D_OPENVINO_VERSION:-2026.5.0}"
PY=/usr/bin/python3   # Debian's interpreter: python3-torch is built for it

"$ROOT/scripts/install-deps.sh" python3-torch python3-numpy python3-venv python3-pip
if [[ ! -x "$VENV/bin/python" ]]; then
  "$PY" -m venv --system-site-packages "$VENV"
fi
constraints="$(mktemp)"
trap 'rm -f "$constraints"' EXIT
"$VENV/bin/python" -c 'import numpy; print(f"numpy=={numpy.__version__}")' >"$constraints"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -c "$constraints" \
  "onnxruntime==$ORT_VERSION" "openvino==$OPENVINO_VERSION"

# Smoke test: a one-conv model exported by torch runs in both engines and matches torch.
"$VENV/bin/python" - <<'PY'
import io
import numpy as np
import torch
import onnxruntime as ort
import openvino as ov
torch.manual_seed(0)
m = torch.nn.Conv2d(8, 4, 3, padding=1).eval()
x = torch.randn(1, 8, 6, 5)
buf = io.BytesIO()
torch.onnx.export(m, x, buf, input_names=["x"], output_names=["y"], opset_version=13)
want = m(x).detach().numpy()
got_ort = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})[0]
compiled = ov.Core().compile_model(ov.Core().read_model(buf.getvalue()), "CPU",
                                   {"INFERENCE_PRECISION_HINT": "f32"})
got_ov = compiled(x.numpy())[0]
assert np.abs(got_ort - want).max() < 1e-4 and np.abs(got_ov - want).max() < 1e-4
print(f"engines env ok: torch {torch.__version__}, numpy {np.__version__}, "
      f"onnxruntime {ort.__version__}, openvino {ov.__version__}")
PY
echo "venv: $VENV (run $VENV/bin/python bench/compare_engines.py --help)"
