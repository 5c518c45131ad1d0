#!/usr/bin/env bash
# Sets up the Python reference of the CenterNet3D network (tools/reference/).
#
#   tools/reference/setup.sh            # venv at build/reference-venv
#   CN3D_REF_VENV=/some/dir tools/reference/setup.sh
#
# What it installs:
#   - Debian: python3-torch, python3-torchvision, python3-numpy, python3-venv (apt-get, as root),
#     and libopenblas0-openmp: Debian's torch and numpy link the generic libblas.so.3, which is
#     the unoptimized reference BLAS (torch.mm ~2 GFLOP/s here) until OpenBLAS takes over that
#     alternative (~40 GFLOP/s); spconv's CPU path does its GEMMs through torch.mm. This changes
#     the system's libblas.so.3 alternative (nothing in the C++ build uses BLAS).
#   - PyPI, into a virtual environment made with --system-site-packages (so it sees Debian's
#     torch): spconv (the CPU build, with its cumm dependency), pinned below.
# Nothing in scripts/test.sh or CI needs any of this.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
VENV="${CN3D_REF_VENV:-$ROOT/build/reference-venv}"
SPCONV_VERSION="${CN3D_REF_SPCONV:-2.3.8}"
CUMM_VERSION="${CN3D_REF_CUMM:-0.7.11}"
# Debian's interpreter: python3-torch is built for it (a pyenv/other python3 on PATH would not see it).
PY=/usr/bin/python3

need_apt=()
for pkg in python3-torch python3-torchvision python3-numpy python3-venv python3-pip libopenblas0-openmp; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need_apt+=("$pkg")
done
if ((${#need_apt[@]})); then
  SUDO=""
  [[ $(id -u) -eq 0 ]] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}"
fi

if [[ ! -x "$VENV/bin/python" ]]; then
  "$PY" -m venv --system-site-packages "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
  "spconv==$SPCONV_VERSION" "cumm==$CUMM_VERSION"

# Smoke test: every library imports and one SubMConv3d runs on the CPU with Debian's torch.
"$VENV/bin/python" - <<'PY'
import numpy, torch, torchvision, spconv, cumm
import spconv.pytorch as spconv_t
torch.manual_seed(0)
idx = torch.tensor([[0, 1, 1, 1], [0, 1, 2, 1]], dtype=torch.int32)
x = spconv_t.SparseConvTensor(torch.ones(2, 3), idx, [4, 4, 4], 1)
y = spconv_t.SubMConv3d(3, 2, 3, bias=False, indice_key="k")(x)
assert y.features.shape == (2, 2)
blas = torch.randn(512, 512)
import time
t = time.perf_counter(); torch.mm(blas, blas); dt = time.perf_counter() - t
print(f"reference env ok: python {__import__('sys').version.split()[0]}, torch {torch.__version__}, "
      f"torchvision {torchvision.__version__}, numpy {numpy.__version__}, "
      f"spconv {spconv.__version__}, cumm {cumm.__version__}; torch.mm 512^3 in {dt * 1e3:.1f} ms")
PY
echo "venv: $VENV (run the reference with $VENV/bin/python tools/reference/centernet3d_ref.py)"
