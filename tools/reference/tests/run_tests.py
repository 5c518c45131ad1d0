#!/usr/bin/env python3
"""Runs every test_* function of tools/reference/tests/test_*.py without pytest, or of the
test_*.py files of the folder given as the argument (tools/train/tests uses it too).
Prints one line per test and a closing 'N passed, N failed'; exit status 1 on any failure."""

import importlib
import os
import sys
import time
import traceback

here = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, here)
import _path  # noqa: E402,F401  (the test folder's own: puts its code on sys.path)

import torch  # noqa: E402

torch.set_num_threads(2)
passed = failed = 0
for fname in sorted(os.listdir(here)):
    if not (fname.startswith("test_") and fname.endswith(".py")):
        continue
    mod = importlib.import_module(fname[:-3])
    for name in sorted(dir(mod)):
        fn = getattr(mod, name)
        if name.startswith("test_") and callable(fn):
            t0 = time.perf_counter()
            try:
                fn()
                passed += 1
                print(f"PASS {fname}::{name} ({time.perf_counter() - t0:.2f} s)")
            except Exception:  # noqa: BLE001
                failed += 1
                print(f"FAIL {fname}::{name}")
                traceback.print_exc()
print(f"{passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
