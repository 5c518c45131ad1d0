"""KITTI frames for training: points, calibration and labels as boxes in the runtime's convention
(LiDAR frame, geometric center, l along the heading, heading theta counter-clockwise from +x;
spec §5: KITTI rotation_y = -theta - pi/2)."""

import json
import math
import os
from dataclasses import dataclass

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SPLIT_FILE = os.path.join(HERE, "split.json")


def shared_kitti_dir():
    root = os.environ.get("CN3D_SHARED_DIR", os.path.join(HERE, "..", "..", "..", "shared"))
    return os.path.join(root, "data", "kitti", "training")


def read_split(name):
    with open(SPLIT_FILE) as f:
        split = json.load(f)
    return list(split[name])


@dataclass
class Calib:
    P2: np.ndarray        # [3, 4]
    R0: np.ndarray        # [3, 3]
    velo_to_cam: np.ndarray  # [3, 4]

    def lidar_to_rect(self, pts):
        """[N, 3] LiDAR -> rectified camera frame."""
        h = np.concatenate([pts, np.ones((pts.shape[0], 1))], axis=1)
        return (self.R0 @ (self.velo_to_cam @ h.T)).T

    def rect_to_lidar(self, pts):
        T = np.eye(4)
        T[:3, :4] = self.velo_to_cam
        R = np.eye(4)
        R[:3, :3] = self.R0
        inv = np.linalg.inv(R @ T)
        h = np.concatenate([pts, np.ones((pts.shape[0], 1))], axis=1)
        return (inv @ h.T).T[:, :3]


def read_calib(path):
    vals = {}
    with open(path) as f:
        for line in f:
            if ":" not in line:
                continue
            key, rest = line.split(":", 1)
            nums = [float(v) for v in rest.split()]
            if nums:
                vals[key.strip()] = np.array(nums, dtype=np.float64)
    r0 = vals.get("R0_rect", vals.get("R_rect"))
    tr = vals.get("Tr_velo_to_cam", vals.get("Tr_velo_cam"))
    if "P2" not in vals or r0 is None or tr is None:
        raise ValueError(f"{path}: needs P2, R0_rect and Tr_velo_to_cam")
    return Calib(vals["P2"].reshape(3, 4), r0.reshape(3, 3), tr.reshape(3, 4))


@dataclass
class Label:
    type: str
    truncated: float
    occluded: int
    bbox: tuple           # 2D box (left, top, right, bottom)
    box: np.ndarray       # [7] x, y, z, l, w, h, theta in the runtime's LiDAR convention
    score: float = 1.0    # the 16th column of a result file; 1 for ground truth


def read_labels(path, calib):
    out = []
    with open(path) as f:
        for line in f:
            v = line.split()
            if len(v) < 15:
                continue
            typ = v[0]
            h, w, l = (float(a) for a in v[8:11])
            loc = np.array([[float(a) for a in v[11:14]]])
            ry = float(v[14])
            bottom = calib.rect_to_lidar(loc)[0]
            theta = wrap_angle(-ry - math.pi / 2)
            box = np.array([bottom[0], bottom[1], bottom[2] + h / 2, l, w, h, theta], np.float64)
            out.append(Label(typ, float(v[1]), int(float(v[2])),
                             tuple(float(a) for a in v[4:8]), box,
                             float(v[15]) if len(v) > 15 else 1.0))
    return out


def read_points(path, features=4):
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % features:
        raise ValueError(f"{path}: {raw.size * 4} bytes is not a whole number of points")
    pts = raw.reshape(-1, features)
    return pts[np.all(np.isfinite(pts), axis=1)].astype(np.float32)


def wrap_angle(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Frame:
    name: str
    points: np.ndarray    # [N, 4]
    labels: list          # [Label]
    calib: Calib


def load_kitti_frame(frame_id, root=None, reduced=True):
    root = root or shared_kitti_dir()
    calib = read_calib(os.path.join(root, "calib", frame_id + ".txt"))
    folder = "velodyne_reduced" if reduced else "velodyne"
    points = read_points(os.path.join(root, folder, frame_id + ".bin"))
    labels = read_labels(os.path.join(root, "label_2", frame_id + ".txt"), calib)
    return Frame(frame_id, points, labels, calib)


def load_scene(bin_path, label_path, calib_path, name=None):
    """A frame in KITTI's file layout from any folder (the procedural scenes of `centernet3d synth`)."""
    calib = read_calib(calib_path)
    return Frame(name or os.path.basename(bin_path), read_points(bin_path), read_labels(label_path, calib),
                 calib)
