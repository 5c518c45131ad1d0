#!/usr/bin/env bash
# Installs what the training pipeline (tools/train/) needs, from Debian's packages: PyTorch and
# torchvision (CPU), NumPy, Matplotlib (loss curves), and OpenBLAS in place of the reference
# BLAS (Debian's torch and numpy link libblas.so.3; the reference BLAS runs torch.mm at a
# twentieth of OpenBLAS's speed). Run the pipeline with /usr/bin/python3, the interpreter
# Debian's torch is built for.
set -euo pipefail
"$(dirname "$0")/../../scripts/install-deps.sh" python3-torch python3-torchvision python3-numpy \
  python3-matplotlib libopenblas0-openmp
/usr/bin/python3 -c 'import torch, torchvision, numpy, matplotlib; print(f"training env ok: torch {torch.__version__}, torchvision {torchvision.__version__}, numpy {numpy.__version__}")'
