"""Shared helpers of the binding tests: where the model, the CLI and the KITTI frames are."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "models" / "kitti-car-small.safetensors"
SHARED = Path(os.environ.get("CN3D_SHARED_DIR", REPO.parent / "shared"))
KITTI = SHARED / "data" / "kitti" / "training"
# The hand-counted frames the C++ tests also name (tests/support/shared_data.h).
FRAMES = ("000000", "000001", "000002", "000003")


def cli_path() -> Path:
    """The centernet3d CLI the results are compared with ($CN3D_CLI, else build/release's)."""
    path = Path(os.environ.get("CN3D_CLI", REPO / "build" / "release" / "host" / "centernet3d"))
    if not os.access(path, os.X_OK):
        pytest.skip(f"no centernet3d CLI at {path} (set CN3D_CLI or run scripts/test.sh)")
    return path


def kitti_dir() -> Path:
    if not (KITTI / "velodyne_reduced").is_dir():
        pytest.skip(f"no KITTI frames in {KITTI} (set CN3D_SHARED_DIR to the shared folder)")
    return KITTI


def run_cli(*args: str) -> str:
    """The CLI's stdout; a failure shows its stderr."""
    done = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, f"centernet3d {' '.join(map(str, args))}: {done.stderr}"
    return done.stdout


def cli_json_lines(*args: str) -> list:
    return [json.loads(line) for line in run_cli(*args).splitlines() if line.startswith("{")]
