"""The detection backends behind ``centernet3d.batch`` and ``centernet3d.rosbag``.

Both take point arrays (float32 [N, 4]) under frame names and give back, per frame, either the
``centernet3d detect`` JSON result ({"frame", "boxes", "timing_ms"}) or {"error": message}, or
the KITTI result text. A frame that fails is reported as such; the other frames still come.

- ``bindings``: the package's own ``centernet3d.Detector`` (nanobind), loaded once per process
  (one per Ray actor).
- ``cli``: the ``centernet3d`` executable, run once per call over a temporary folder of the
  call's frames (one model load per batch, not per frame). Found through the ``cli`` argument,
  ``$CN3D_CLI``, ``centernet3d`` on PATH, or the source tree's ``build/release/host/centernet3d``.
- ``auto``: bindings when the package's compiled module imports, else the CLI.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

BACKENDS = ("auto", "bindings", "cli")
POINT_SUFFIXES = (".bin", ".npy")


class BackendError(Exception):
    """No usable backend, or a backend that cannot start (bad model, no device, ...)."""


def read_points(path: str | Path) -> np.ndarray:
    """A KITTI-style .bin (float32 x, y, z, intensity records) or an [N, 4] .npy -> float32 [N, 4].

    Raises ValueError naming the file for anything else.
    """
    path = Path(path)
    try:
        if path.suffix == ".npy":
            points = np.load(path, allow_pickle=False)
            if points.ndim != 2 or points.shape[1] != 4:
                raise ValueError(f"point file {path}: shape {points.shape}, expected [N, 4]")
            points = np.ascontiguousarray(points, dtype=np.float32)
        else:
            raw = path.read_bytes()
            if len(raw) % 16:
                raise ValueError(f"point file {path}: size {len(raw)} bytes is not a multiple of "
                                 f"the 16-byte point record (4 float32 values)")
            points = np.frombuffer(raw, dtype="<f4").reshape(-1, 4).astype(np.float32)
    except OSError as err:
        raise ValueError(f"point file {path}: {err.strerror or err}") from None
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise ValueError(f"point file {path}: {bad} point(s) with NaN or infinite values")
    return points


def find_cli(cli: str | None = None) -> str:
    """The centernet3d executable (see the module's doc for the search order)."""
    candidates = [cli, os.environ.get("CN3D_CLI"), shutil.which("centernet3d"),
                  str(Path(__file__).resolve().parents[2] / "build/release/host/centernet3d")]
    for candidate in candidates:
        if candidate and os.access(candidate, os.X_OK) and Path(candidate).is_file():
            return candidate
    raise BackendError("no centernet3d executable: pass --cli, set CN3D_CLI, put it on PATH, "
                       "or build it (scripts/test.sh builds build/release/host/centernet3d)")


class CliDetector:
    """Detection through the ``centernet3d`` executable (see the module's doc)."""

    name = "cli"

    def __init__(self, model, device=None, score_threshold=None, top_k=None, cli=None):
        self.cli = find_cli(cli)
        if not Path(model).is_file():
            raise BackendError(f"model file {model}: no such file")
        self.args = ["--model", str(model)]
        if device is not None:
            self.args += ["--device", str(device)]
        if score_threshold is not None:
            self.args += ["--threshold", repr(float(score_threshold))]
        if top_k is not None:
            self.args += ["--top-k", str(int(top_k))]

    def _run(self, frames, extra, suffix):
        """Runs the CLI over frames [(name, points)] -> {name: file text or error message}."""
        with tempfile.TemporaryDirectory(prefix="cn3d-batch-") as tmp:
            inputs, outputs = Path(tmp, "in"), Path(tmp, "out")
            inputs.mkdir()
            for name, points in frames:
                np.ascontiguousarray(points, dtype="<f4").tofile(inputs / f"{name}.bin")
            proc = subprocess.run([self.cli, "detect", *self.args, "--points", str(inputs),
                                   "--output", str(outputs), *extra],
                                  capture_output=True, text=True, check=False)
            texts = {}
            for name, _ in frames:
                result = outputs / f"{name}{suffix}"
                if proc.returncode == 0 and result.is_file():
                    texts[name] = result.read_text()
            if proc.returncode == 0:
                return texts
            message = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
            if len(frames) == 1:
                return {frames[0][0]: RuntimeError(message)}
            # A failed run wrote what it could (the CLI skips a frame it cannot do; a device
            # error ends the run): find which frames failed by running them one by one.
            found = {}
            for frame in frames:
                found.update(self._run([frame], extra, suffix))
            return found

    def detect_many(self, frames: Sequence[tuple[str, np.ndarray]]) -> list[dict]:
        texts = self._run(frames, ["--format", "json"], ".json")
        return [{"error": str(t)} if isinstance(t, Exception) else json.loads(t)
                for t in (texts.get(name, RuntimeError("no result written")) for name, _ in frames)]

    def kitti_many(self, frames, calib, image_size) -> list[str | dict]:
        texts = self._run(frames, ["--format", "kitti", "--calib", str(calib),
                                   "--image-size", str(image_size)], ".txt")
        return [{"error": str(t)} if isinstance(t, Exception) else t
                for t in (texts.get(name, RuntimeError("no result written")) for name, _ in frames)]


def read_image_sizes(option: str | Path) -> dict[str, tuple[int, int]] | tuple[int, int]:
    """'W,H' -> (W, H); an image_sizes.txt file ("frame W H" lines) -> {frame: (W, H)}."""
    text = str(option)
    if "," in text and not Path(text).exists():
        width, height = (int(v) for v in text.split(","))
        return width, height
    sizes = {}
    for number, line in enumerate(Path(text).read_text().splitlines(), 1):
        if line.strip():
            try:
                frame, width, height = line.split()
                sizes[frame] = (int(width), int(height))
            except ValueError:
                raise ValueError(f"{text}:{number}: expected 'frame W H', got {line!r}") from None
    return sizes


class BindingsDetector:
    """Detection through the package's compiled ``Detector``; results are the CLI's, through
    ``Detection.to_dict()`` and ``Detection.to_kitti()``."""

    name = "bindings"

    def __init__(self, model, device=None, score_threshold=None, top_k=None):
        from . import Detector

        try:
            self.detector = Detector(model, device, score_threshold, top_k)
        except (RuntimeError, ValueError, OSError) as err:
            raise BackendError(f"model {model}: {err}") from None

    def _detect(self, points):
        try:
            return self.detector.detect(points), None
        except (RuntimeError, ValueError, TypeError) as err:
            return None, str(err)

    def detect_many(self, frames: Sequence[tuple[str, np.ndarray]]) -> list[dict]:
        results = []
        for name, points in frames:
            detection, error = self._detect(points)
            results.append({"error": error} if error is not None
                           else {"frame": name, **detection.to_dict()})
        return results

    def kitti_many(self, frames, calib, image_size) -> list[str | dict]:
        sizes = read_image_sizes(image_size)
        results = []
        for name, points in frames:
            detection, error = self._detect(points)
            if error is None:
                size = sizes if isinstance(sizes, tuple) else sizes.get(name)
                calib_file = Path(calib) / f"{name}.txt" if Path(calib).is_dir() else Path(calib)
                try:
                    if size is None:
                        raise ValueError(f"{image_size}: no image size for frame {name}")
                    results.append(detection.to_kitti(calib_file, size))
                    continue
                except (RuntimeError, ValueError, OSError) as err:
                    error = str(err)
            results.append({"error": error})
        return results


def bindings_available() -> bool:
    """Whether the package's compiled Detector imports (`pip install .` builds it)."""
    try:
        from . import Detector  # noqa: F401
    except ImportError:
        return False
    return True


def make_detector(backend="auto", model=None, device=None, score_threshold=None, top_k=None,
                  cli=None):
    """A detector of the chosen backend with detect_many() and kitti_many()."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r} (one of {', '.join(BACKENDS)})")
    if backend == "bindings" or (backend == "auto" and bindings_available()):
        if not bindings_available():
            raise BackendError("the centernet3d bindings are not built (pip install .), "
                               "use --backend cli")
        return BindingsDetector(model, device, score_threshold, top_k)
    return CliDetector(model, device, score_threshold, top_k, cli)
