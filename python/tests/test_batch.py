"""centernet3d.batch on a real Ray cluster: a head and one worker node on 127.0.0.1, started here
and torn down at the end (python/centernet3d/batch_cluster.py).

The results must equal `centernet3d detect`'s over the same folder, file for file; a worker
process killed mid-run must lose no frame and write none twice. Inputs: KITTI frames from
../shared (thinned to a quarter of their points: the test is about the plumbing) when present,
else the CLI's procedural scenes. Needs the centernet3d executable ($CN3D_CLI, set by ctest).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray")

from centernet3d import batch  # noqa: E402
from centernet3d.batch_backend import read_points  # noqa: E402
from centernet3d.batch_cluster import LocalCluster, actor_processes  # noqa: E402

PYTHON_DIR = Path(__file__).resolve().parents[1]
RUN_TIMEOUT = 600  # seconds for one batch run on the cluster
# Enough frames that, on an idle machine, a run is still going when the kill test finds an actor
# (with 6 the run was 5 frames in before the kill at low load, and the test rightly refused).
FRAMES = 20


def cli_path() -> str:
    cli = os.environ.get("CN3D_CLI", str(PYTHON_DIR.parent / "build/release/host/centernet3d"))
    if not os.access(cli, os.X_OK):
        pytest.skip(f"no centernet3d executable at {cli} (set CN3D_CLI)")
    return cli


@pytest.fixture(scope="module")
def cli():
    return cli_path()


@pytest.fixture(scope="module")
def work(tmp_path_factory, cli):
    """A tiny random model, FRAMES point files, and `centernet3d detect`'s results for them."""
    root = tmp_path_factory.mktemp("batch")
    model = root / "tiny.safetensors"
    subprocess.run([cli, "random-model", "--config", str(PYTHON_DIR.parent / "models/tiny-test.json"),
                    "--seed", "0", "--output", str(model)], check=True, capture_output=True)
    frames = root / "frames"
    frames.mkdir()
    shared = Path(os.environ.get("CN3D_SHARED_DIR", PYTHON_DIR.parents[1] / "shared"))
    kitti = sorted((shared / "data/kitti/training/velodyne_reduced").glob("*.bin"))[:FRAMES]
    if len(kitti) == FRAMES:
        for path in kitti:
            read_points(path)[::4].tofile(frames / path.name)
        print("inputs: KITTI frames", kitti[0].stem, "...", kitti[-1].stem)
    else:
        for seed in range(FRAMES):
            subprocess.run([cli, "synth", "--seed", str(seed), "--output",
                            str(frames / f"scene{seed:02d}.bin")], check=True, capture_output=True)
        print(f"inputs: procedural scenes (no KITTI frames under {shared})")
    calib = root / "calib.txt"
    subprocess.run([cli, "synth", "--seed", "0", "--output", str(root / "scene.bin"),
                    "--calib", str(calib)], check=True, capture_output=True)
    reference = {}
    for fmt, extra in (("json", []), ("kitti", ["--calib", str(calib), "--image-size", "1242,375"])):
        out = root / f"reference-{fmt}"
        subprocess.run([cli, "detect", "--model", str(model), "--points", str(frames), "--output",
                        str(out), "--format", fmt, *extra], check=True, capture_output=True)
        reference[fmt] = out
    return {"root": root, "model": model, "frames": frames, "calib": calib, "reference": reference}


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(worker_nodes=1, cpus_per_node=1, timeout=180) as running:
        yield running


def run_batch(cluster, work, output, *extra, wait=True):
    command = [sys.executable, "-m", "centernet3d.batch", "--address", cluster.address,
               "--model", str(work["model"]), "--output", str(output), "--workers", "2",
               "--threads-per-worker", "1", *extra]
    env = dict(cluster.env, CN3D_CLI=cli_path())
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    if not wait:
        return proc
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT)
    return proc.returncode, stdout, stderr


def comparable(path: Path):
    if path.suffix == ".json":
        result = json.loads(path.read_text())
        result.pop("timing_ms")
        return result
    return path.read_text()


def assert_same_results(output: Path, reference: Path):
    names = sorted(p.name for p in reference.iterdir())
    assert sorted(p.name for p in output.iterdir()) == names
    for name in names:
        assert comparable(output / name) == comparable(reference / name), name


def test_results_equal_the_single_process_run_file_for_file(cluster, work, tmp_path):
    out = tmp_path / "out"
    code, _, stderr = run_batch(cluster, work, out, "--inputs", str(work["frames"]), "--batch-size", "2")
    assert code == 0, stderr
    assert_same_results(out, work["reference"]["json"])
    assert len(cluster.alive_nodes()) == 2  # which actor takes which batch is Ray's choice


def test_kitti_results_and_inputs_given_one_by_one(cluster, work, tmp_path):
    out = tmp_path / "kitti"
    files = sorted(str(p) for p in work["frames"].iterdir())
    code, _, stderr = run_batch(cluster, work, out, "--inputs", *files, "--format", "kitti",
                                "--calib", str(work["calib"]), "--image-size", "1242,375")
    assert code == 0, stderr
    assert_same_results(out, work["reference"]["kitti"])


def test_a_killed_worker_loses_no_frame(cluster, work, tmp_path):
    out = tmp_path / "out"
    proc = run_batch(cluster, work, out, "--inputs", str(work["frames"]), "--batch-size", "1",
                     wait=False)
    deadline = time.monotonic() + RUN_TIMEOUT
    victim = None
    try:
        while victim is None:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "no result before the deadline"
            done = len(list(out.glob("*.json"))) if out.exists() else 0
            actors = sorted(set(actor_processes()) & set(cluster.processes()))  # ours only
            if done >= 1 and actors:
                assert done < FRAMES - 1, f"the run was almost over ({done} frames) before the kill"
                victim = actors[0]
                os.kill(victim, signal.SIGKILL)
            time.sleep(0.2)
        _, stderr = proc.communicate(timeout=max(1, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert f"written: {FRAMES}, failed: 0" in stderr, stderr
    assert_same_results(out, work["reference"]["json"])
    assert victim not in actor_processes()


def test_bad_frames_are_reported_and_the_rest_done(cluster, work, tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    for path in sorted(work["frames"].iterdir())[:2]:
        (inputs / path.name).symlink_to(path)
    (inputs / "cut.bin").write_bytes(b"\0" * 100)
    nan = np.ones((50, 4), np.float32)
    nan[7, 1] = np.nan
    nan.tofile(inputs / "nan.bin")
    out = tmp_path / "out"
    code, _, stderr = run_batch(cluster, work, out, "--inputs", str(inputs), "--batch-size", "4")
    assert code == 1
    assert "error: cut: point file" in stderr and "not a multiple of the 16-byte" in stderr
    assert "error: nan: point file" in stderr and "1 point(s) with NaN" in stderr
    assert "written: 2, failed: 2" in stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(
        p.stem + ".json" for p in sorted(work["frames"].iterdir())[:2])


def test_bad_arguments_fail_before_any_work(tmp_path, work):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    frame = next(work["frames"].iterdir())
    for folder in ("a", "b"):
        (tmp_path / folder / frame.name).symlink_to(frame)
    with pytest.raises(ValueError, match="have the same name"):
        batch.list_inputs([tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="nowhere: no such file"):
        batch.list_inputs([tmp_path / "nowhere"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no .bin or .npy point files"):
        batch.list_inputs([tmp_path / "empty"])
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "centernet3d.batch", "--inputs", str(tmp_path / "a"),
                           "--output", str(tmp_path / "out"), "--model", str(tmp_path / "none.safetensors")],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1 and "none.safetensors: no such file" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "centernet3d.batch", "--inputs", str(tmp_path / "a"),
                           "--output", str(tmp_path / "out"), "--model", str(work["model"]),
                           "--format", "kitti"], env=env, capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 1 and "KITTI results need a calib" in proc.stderr
