"""centernet3d.Detector: the same boxes as the CLI bit for bit, clear errors for bad arrays (never
a crash), and two Detectors running at once in two Python threads."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

import centernet3d
from bindings_support import FRAMES, MODEL, cli_path, kitti_dir, run_cli


@pytest.fixture(scope="module")
def detector():
    return centernet3d.Detector(MODEL, score_threshold=0.05)


@pytest.fixture(scope="module")
def scene():
    return centernet3d.synth(seed=0)["points"]


def frame_folder(tmp_path, frames=FRAMES):
    """A folder of links to some KITTI frames, so one CLI run detects them all."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for frame in frames:
        (folder / f"{frame}.bin").symlink_to(kitti_dir() / "velodyne_reduced" / f"{frame}.bin")
    return folder



# Same results as the CLI, bit for bit.

def test_real_frames_match_the_cli_bit_for_bit(detector, tmp_path):
    folder = frame_folder(tmp_path)
    cli = [json.loads(line) for line in
           run_cli("detect", "--model", MODEL, "--points", folder, "--threshold", "0.05")
           .splitlines() if line.startswith("{")]
    assert [r["frame"] for r in cli] == list(FRAMES)
    total = 0
    for expected in cli:
        points, dropped = centernet3d.read_point_file(folder / f"{expected['frame']}.bin")
        assert dropped == 0
        got = detector.detect(points).to_dict()
        # float32 -> double is exact and the CLI's JSON round-trips doubles: == is bit equality.
        assert got["boxes"] == expected["boxes"], expected["frame"]
        assert list(got["timing_ms"]) == list(expected["timing_ms"])
        total += len(expected["boxes"])
    assert total > 0, "the comparison needs boxes"


def test_synthetic_scene_matches_the_cli(detector, scene):
    expected = json.loads(run_cli("detect", "--model", MODEL, "--threshold", "0.05"))
    result = detector.detect(scene)
    assert result.to_dict()["boxes"] == expected["boxes"]
    assert len(result) > 0


def test_kitti_export_matches_the_cli(detector, tmp_path):
    kitti = kitti_dir()
    folder = frame_folder(tmp_path, FRAMES[:2])
    out = tmp_path / "kitti"
    run_cli("detect", "--model", MODEL, "--points", folder, "--threshold", "0.05", "--format",
            "kitti", "--calib", kitti / "calib", "--image-size", kitti / "image_sizes.txt",
            "--output", out)
    sizes = {line.split()[0]: (int(line.split()[1]), int(line.split()[2]))
             for line in (kitti / "image_sizes.txt").read_text().splitlines() if line.strip()}
    for frame in FRAMES[:2]:
        points, _ = centernet3d.read_point_file(folder / f"{frame}.bin")
        text = detector.detect(points).to_kitti(kitti / "calib" / f"{frame}.txt", sizes[frame])
        assert text == (out / f"{frame}.txt").read_text(), frame


def test_evaluate_matches_the_cli(detector, tmp_path):
    kitti = kitti_dir()
    results = tmp_path / "results"
    results.mkdir()
    for frame in FRAMES:
        points, _ = centernet3d.read_point_file(kitti / "velodyne_reduced" / f"{frame}.bin")
        (results / f"{frame}.txt").write_text(
            detector.detect(points).to_kitti(kitti / "calib" / f"{frame}.txt"))
    ours = centernet3d.evaluate(kitti / "label_2", results, ["Car"], list(FRAMES))
    cli_json = tmp_path / "ap.json"
    run_cli("eval", "--labels", kitti / "label_2", "--detections", results, "--classes", "Car",
            "--frames", ",".join(FRAMES), "--output", cli_json)
    assert ours == json.loads(cli_json.read_text())
    assert ours["frames"] == len(FRAMES) and ours["detections"] > 0


def test_velocity_models_return_velocities(tmp_path):
    config = json.loads((MODEL.parent / "tiny-test.json").read_text())
    config["voxelization"]["num_point_features"] = 5
    config["network"]["velocity"] = True
    config["decode"]["score_threshold"] = 0.0
    (tmp_path / "velocity.json").write_text(json.dumps(config))
    model = tmp_path / "velocity.safetensors"
    run_cli("random-model", "--config", tmp_path / "velocity.json", "--seed", "1", "--output",
            model)
    points = centernet3d.synth(seed=2, num_features=5)["points"]
    result = centernet3d.Detector(model).detect(points)
    assert result.velocity is not None and result.velocity.shape == (len(result), 2)
    assert len(result) > 0
    expected = json.loads(run_cli("detect", "--model", model, "--seed", "2"))
    assert result.to_dict()["boxes"] == expected["boxes"]


# What comes back.

def test_result_arrays(detector, scene):
    r = detector.detect(scene)
    k = len(r)
    assert r.class_index.dtype == np.int32 and r.class_index.shape == (k,)
    assert r.score.dtype == np.float32 and r.boxes.dtype == np.float32
    assert r.boxes.shape == (k, 7) and r.velocity is None
    assert list(r.class_name) == [detector.classes[i] for i in r.class_index]
    assert np.all(np.diff(r.score) <= 0), "score descending"
    np.testing.assert_array_equal(r.yaw, r.boxes[:, 6])
    assert np.all((r.yaw >= -np.pi) & (r.yaw < np.pi))
    assert list(r.timing_ms) == ["voxelize", "voxel_features", "sparse_encoder", "backbone",
                                 "head", "decode", "total"]
    assert r.voxelization["points_in"] == len(scene) and r.num_voxels > 0


def test_options_override_the_model_config(scene):
    few = centernet3d.Detector(MODEL, device="cpu", score_threshold=0.0, top_k=3)
    assert few.top_k == 3 and few.score_threshold == 0.0
    assert len(few.detect(scene)) == 3
    assert len(centernet3d.Detector(MODEL, score_threshold=1.0).detect(scene)) == 0


def test_input_is_not_modified_and_may_be_read_only(detector, scene):
    frozen = scene.copy()
    frozen.setflags(write=False)
    before = frozen.tobytes()
    a = detector.detect(frozen)
    assert frozen.tobytes() == before
    np.testing.assert_array_equal(a.boxes, detector.detect(scene).boxes)


def test_devices():
    devices = centernet3d.devices()
    assert devices and {"index", "name", "platform", "type"} <= set(devices[0])
    assert centernet3d.selected_device("cpu")["type"] == "CPU"


# Bad input: a clear exception, never a crash, and the Detector still works afterwards.

BAD_ARRAYS = [
    ("float64", lambda p: p.astype(np.float64), TypeError, r"must be float32, got float64"),
    ("int32", lambda p: p.astype(np.int32), TypeError, r"must be float32, got int32"),
    ("big-endian", lambda p: p.astype(">f4"), TypeError, r"must be float32, got >f4"),
    ("list", lambda p: p.tolist(), TypeError, r"must be a NumPy array, got list"),
    ("None", lambda p: None, TypeError, r"must be a NumPy array, got NoneType"),
    ("1-D", lambda p: p.ravel(), ValueError, r"must have 2 dimensions, got 1"),
    ("3-D", lambda p: p[None], ValueError, r"must have 2 dimensions, got 3"),
    ("3 features", lambda p: p[:, :3].copy(), ValueError, r"expects 4 features per point"),
    ("5 features", lambda p: np.hstack([p, p[:, :1]]), ValueError, r"expects 4 features"),
    ("empty", lambda p: p[:0], ValueError, r"points is empty"),
    ("strided rows", lambda p: p[::2], ValueError, r"not C-contiguous"),
    ("Fortran order", lambda p: np.asfortranarray(p), ValueError, r"not C-contiguous"),
    ("misaligned", lambda p: np.frombuffer(b"\0" + p.tobytes(), np.float32,
                                           p.size, 1).reshape(p.shape),
     ValueError, r"not aligned"),
    ("NaN", lambda p: _with(p, 7, 1, np.nan), ValueError, r"points\[7, 1\] is nan"),
    ("Inf", lambda p: _with(p, 3, 0, np.inf), ValueError, r"points\[3, 0\] is inf"),
]


def _with(points, row, column, value):
    out = points.copy()
    out[row, column] = value
    return out


@pytest.mark.parametrize("name,make,error,message", BAD_ARRAYS, ids=[b[0] for b in BAD_ARRAYS])
def test_bad_arrays_raise_clearly(detector, scene, name, make, error, message):
    with pytest.raises(error, match=message):
        detector.detect(make(scene))
    assert detector.usable


def test_hostile_values_do_not_crash(detector):
    rng = np.random.default_rng(0)
    for points in (rng.normal(0, 1e30, (5000, 4)), np.full((3, 4), 1e38), np.zeros((1, 4)),
                   rng.uniform(-100, 100, (200_000, 4))):
        r = detector.detect(points.astype(np.float32))
        assert r.voxelization["points_in"] == len(points)


def test_bad_construction_raises_with_the_cpp_message(tmp_path):
    with pytest.raises(RuntimeError, match="no such file"):
        centernet3d.Detector(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a model")
    with pytest.raises(RuntimeError, match="junk.safetensors"):
        centernet3d.Detector(tmp_path / "junk.safetensors")
    with pytest.raises(RuntimeError, match="no OpenCL device matches 'nosuch'"):
        centernet3d.Detector(MODEL, device="nosuch")
    with pytest.raises(ValueError, match="score threshold"):
        centernet3d.Detector(MODEL, score_threshold=-1.0)
    with pytest.raises(ValueError, match="top-K"):
        centernet3d.Detector(MODEL, top_k=0)


# Threads.

def test_two_detectors_in_two_threads_run_at_once(scene):
    detectors = [centernet3d.Detector(MODEL, score_threshold=0.05) for _ in range(2)]
    expected = detectors[0].detect(scene).boxes
    barrier = threading.Barrier(2)
    spans, results, errors = [[], []], [[], []], []

    def work(i):
        try:
            barrier.wait()
            for _ in range(3):
                start = time.perf_counter()
                results[i].append(detectors[i].detect(scene).boxes)
                spans[i].append((start, time.perf_counter()))
        except Exception as error:  # noqa: BLE001 (reported below)
            errors.append(error)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for boxes in results[0] + results[1]:
        np.testing.assert_array_equal(boxes, expected)
    # With the GIL held during detect() the two threads' calls could not overlap.
    overlaps = [(a, b) for a in spans[0] for b in spans[1] if a[0] < b[1] and b[0] < a[1]]
    assert overlaps, f"no two detect() calls overlapped: {spans}"
