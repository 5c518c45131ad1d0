"""centernet3d: the centernet3d-cl OpenCL runtime of the CenterNet3D LiDAR detector, from Python.

    import centernet3d
    detector = centernet3d.Detector("models/kitti-car-small.safetensors")
    points, _ = centernet3d.read_point_file("000000.bin")      # float32 [N, 4]
    result = detector.detect(points)                            # a Detection
    for name, score, box in zip(result.class_name, result.score, result.boxes): ...

Boxes are in the runtime's one convention (docs/api.md): LiDAR frame, (x, y, z) the geometric
centre, (l, w, h) metres with l along the heading, yaw counter-clockwise from +x in [-pi, pi).
Errors raise with the C++ message: ValueError / TypeError for bad input, RuntimeError for bad
files, DeviceError (a RuntimeError) for OpenCL failures.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from ._core import DeviceError, devices, selected_device, write_point_file

__all__ = [
    "Detection",
    "Detector",
    "DeviceError",
    "devices",
    "evaluate",
    "read_point_file",
    "selected_device",
    "synth",
    "write_point_file",
]

PathLike = Union[str, os.PathLike]


@dataclass(frozen=True)
class Detection:
    """One frame's boxes (K of them, score descending) as NumPy arrays, and its timings."""

    class_index: np.ndarray  # int32 [K], indexes classes
    class_name: np.ndarray  # str [K]
    score: np.ndarray  # float32 [K]
    boxes: np.ndarray  # float32 [K, 7]: x, y, z, l, w, h, yaw
    velocity: Optional[np.ndarray]  # float32 [K, 2] (vx, vy m/s) for velocity models, else None
    timing_ms: Dict[str, float]  # per stage, in execution order, and "total"
    voxelization: Dict[str, int]  # points kept and dropped, and why
    num_voxels: int
    candidates: int  # peaks above the threshold before top-K
    classes: Tuple[str, ...] = field(repr=False)

    x = property(lambda self: self.boxes[:, 0])
    y = property(lambda self: self.boxes[:, 1])
    z = property(lambda self: self.boxes[:, 2])
    l = property(lambda self: self.boxes[:, 3])  # noqa: E741 (the box convention's name)
    w = property(lambda self: self.boxes[:, 4])
    h = property(lambda self: self.boxes[:, 5])
    yaw = property(lambda self: self.boxes[:, 6])

    def __len__(self) -> int:
        return len(self.score)

    def to_kitti(self, calib: PathLike, image_size: Tuple[int, int] = (1242, 375)) -> str:
        """The frame's KITTI label_2 result file text (the CLI's `detect --format kitti`)."""
        lines = _core.kitti_lines(self.class_index, self.score, self.boxes, list(self.classes),
                                  os.fspath(calib), int(image_size[0]), int(image_size[1]))
        return "".join(line + "\n" for line in lines)

    def to_dict(self) -> dict:
        """The CLI's JSON for one frame (`detect` without --output), less the frame name."""
        boxes = []
        for i in range(len(self)):
            box = {"class": str(self.class_name[i]), "score": float(self.score[i])}
            box.update(zip("x y z l w h yaw".split(), map(float, self.boxes[i])))
            if self.velocity is not None:
                box["vx"], box["vy"] = map(float, self.velocity[i])
            boxes.append(box)
        return {"boxes": boxes, "timing_ms": dict(self.timing_ms)}


class Detector:
    """A model on one OpenCL device, every kernel built and buffer allocated up front.

    device: "cpu", "gpu", "P:D" (see devices()) or part of a device or platform name; None:
    $CN3D_DEVICE, else the first GPU, else the first CPU. score_threshold and top_k override the
    model config's. detect() releases the GIL: use one Detector per thread for parallel work.
    """

    def __init__(self, model_path: PathLike, device: Optional[str] = None,
                 score_threshold: Optional[float] = None, top_k: Optional[int] = None):
        self._detector = _core.Detector(os.fspath(model_path), device, score_threshold, top_k)
        self.classes: Tuple[str, ...] = tuple(self._detector.classes)
        self._class_names = np.array(self.classes)

    @property
    def num_point_features(self) -> int:
        return self._detector.num_point_features

    @property
    def score_threshold(self) -> float:
        return self._detector.score_threshold

    @property
    def top_k(self) -> int:
        return self._detector.top_k

    @property
    def device(self) -> dict:
        return self._detector.device

    @property
    def usable(self) -> bool:
        """False after a device error that left the queue unusable; make a new Detector."""
        return self._detector.usable

    def detect(self, points: np.ndarray) -> Detection:
        """Boxes for points, a float32 [N, num_point_features] C-contiguous array, read in place.

        Another dtype or layout, an empty array, NaN or Inf: TypeError / ValueError saying what
        to change (nothing is converted behind your back).
        """
        r = self._detector.detect(points)
        timing = dict(r["timing"])
        timing["total"] = sum(ms for _, ms in r["timing"])
        return Detection(class_index=r["class_index"], class_name=self._class_names[r["class_index"]],
                         score=r["score"], boxes=r["box"], velocity=r["velocity"], timing_ms=timing,
                         voxelization=r["voxelization"], num_voxels=r["num_voxels"],
                         candidates=r["candidates"], classes=self.classes)


def read_point_file(path: PathLike, num_features: int = 4) -> Tuple[np.ndarray, int]:
    """A KITTI-style .bin file as float32 [N, num_features], and how many NaN/Inf points the
    reader dropped (the CLI's reader, same checks and errors)."""
    return _core.read_point_file(os.fspath(path), num_features)


def synth(seed: int = 0, num_features: int = 4, camera_view: bool = True) -> dict:
    """The built-in procedural street scan (docs/synthetic-scene.md): "points" float32 [N, F],
    "objects" (dicts in the box convention), "kitti_labels" (label_2 lines) and "kitti_calib"
    (the calib file text). Same seed, same bits."""
    return _core.synth(seed, num_features, camera_view)


def evaluate(labels: PathLike, detections: PathLike, classes: Sequence[str] = ("Car",),
             frames: Optional[List[str]] = None) -> dict:
    """KITTI AP (`centernet3d eval`) of result files against label_2 files, as the JSON dict
    `eval --output` writes."""
    return _core.evaluate(os.fspath(labels), os.fspath(detections), list(classes), frames)
