"""centernet3d.read_point_file, write_point_file and synth: the CLI's formats and scenes."""

from __future__ import annotations

import numpy as np
import pytest

import centernet3d
from bindings_support import run_cli


def test_synth_is_deterministic_and_matches_the_cli(tmp_path):
    a, b = centernet3d.synth(seed=3), centernet3d.synth(seed=3)
    assert a["points"].dtype == np.float32 and a["points"].shape[1] == 4
    assert a["points"].tobytes() == b["points"].tobytes()
    assert a["objects"] and a["kitti_labels"] and "P2:" in a["kitti_calib"]
    run_cli("synth", "--seed", "3", "--output", tmp_path / "s.bin", "--labels", tmp_path / "s.txt",
            "--calib", tmp_path / "c.txt")
    assert (tmp_path / "s.bin").read_bytes() == a["points"].tobytes()
    assert (tmp_path / "s.txt").read_text() == "".join(l + "\n" for l in a["kitti_labels"])
    assert (tmp_path / "c.txt").read_text() == a["kitti_calib"]
    full = centernet3d.synth(seed=3, num_features=5, camera_view=False)["points"]
    assert full.shape[1] == 5 and len(full) > len(a["points"])


def test_point_files_round_trip(tmp_path):
    points = centernet3d.synth(seed=1)["points"]
    centernet3d.write_point_file(tmp_path / "p.bin", points)
    again, dropped = centernet3d.read_point_file(tmp_path / "p.bin")
    assert dropped == 0 and again.tobytes() == points.tobytes()


def test_reader_drops_non_finite_points_and_counts_them(tmp_path):
    points = np.arange(40, dtype=np.float32).reshape(10, 4)
    points[2, 1] = np.nan
    points.tofile(tmp_path / "nan.bin")
    read, dropped = centernet3d.read_point_file(tmp_path / "nan.bin")
    assert dropped == 1 and read.shape == (9, 4)


def test_bad_point_files_name_the_file(tmp_path):
    with pytest.raises(RuntimeError, match="missing.bin"):
        centernet3d.read_point_file(tmp_path / "missing.bin")
    (tmp_path / "ragged.bin").write_bytes(b"\0" * 10)
    with pytest.raises(RuntimeError, match="ragged.bin"):
        centernet3d.read_point_file(tmp_path / "ragged.bin")
    with pytest.raises(ValueError):
        centernet3d.read_point_file(tmp_path / "ragged.bin", num_features=2)
    with pytest.raises(ValueError, match="F >= 3"):
        centernet3d.write_point_file(tmp_path / "x.bin", np.zeros((3, 2), np.float32))
