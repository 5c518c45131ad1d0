"""Training augmentation in the order of the authors' code (../shared/spec/training.md §2):
ground-truth sampling, per-object noise, horizontal flip, global rotation and scale.

A sample is (points [N, 4] float32, boxes [M, 7] float64 in the runtime convention, names [M]).
Every random draw comes from the numpy Generator passed in, so a seeded run is repeatable.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from boxes import bev_collides, points_in_boxes, points_in_footprints


@dataclass
class Instance:
    name: str
    box: np.ndarray       # [7]
    points: np.ndarray    # [P, 4], absolute LiDAR coordinates of the source frame
    source: str


@dataclass
class GtDatabase:
    """Object instances cut from training frames: the points inside each labelled box."""
    by_class: dict = field(default_factory=dict)

    def add_frame(self, frame_name, points, boxes, names, min_points=5):
        inside = points_in_boxes(points, boxes, enlarge=0.05)
        for j, name in enumerate(names):
            pts = points[inside[j]]
            if pts.shape[0] >= min_points:
                self.by_class.setdefault(name, []).append(
                    Instance(name, np.asarray(boxes[j], np.float64), pts.copy(), frame_name))

    def count(self, name):
        return len(self.by_class.get(name, []))


@dataclass
class AugmentOptions:
    sample_counts: dict = field(default_factory=lambda: {"Car": 15})
    noise_translation_std: tuple = (0.5, 0.5, 0.05)
    noise_rotation: float = math.pi / 4
    flip: bool = True
    global_rotation: float = math.pi / 4
    global_scale: tuple = (0.95, 1.05)


def gt_sample(points, boxes, names, db, counts, rng, source=None):
    """Paste up to counts[name] instances (skipping ones from `source`, the frame itself) whose
    BEV footprint collides with no box of the scene; the scene's points in a pasted footprint are
    removed first (spec §2)."""
    pasted_boxes, pasted_pts, pasted_names = [], [], []
    all_boxes = [b for b in boxes]
    for name, want in counts.items():
        pool = [i for i in db.by_class.get(name, []) if i.source != source]
        if not pool or want <= 0:
            continue
        for k in rng.permutation(len(pool))[:want]:
            inst = pool[k]
            if bev_collides(inst.box, np.array(all_boxes).reshape(-1, 7)):
                continue
            all_boxes.append(inst.box)
            pasted_boxes.append(inst.box)
            pasted_pts.append(inst.points)
            pasted_names.append(name)
    if not pasted_boxes:
        return points, boxes, names
    pb = np.array(pasted_boxes)
    keep = ~points_in_footprints(points, pb, enlarge=0.1)
    points = np.concatenate([points[keep]] + pasted_pts).astype(np.float32)
    return (points, np.concatenate([boxes.reshape(-1, 7), pb]), list(names) + pasted_names)


def _rotate_z(xy, angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([xy[:, 0] * c - xy[:, 1] * s, xy[:, 0] * s + xy[:, 1] * c], axis=1)


def object_noise(points, boxes, opts, rng, tries=10):
    """Move and turn each object with its points; a move that collides with another box is
    retried, then dropped (the object stays)."""
    boxes = boxes.copy()
    if boxes.shape[0] == 0:
        return points, boxes
    inside = points_in_boxes(points, boxes, enlarge=0.05)
    points = points.copy()
    for j in range(boxes.shape[0]):
        for _ in range(tries):
            t = rng.normal(0.0, opts.noise_translation_std)
            r = rng.uniform(-opts.noise_rotation, opts.noise_rotation)
            nb = boxes[j].copy()
            nb[:3] += t
            nb[6] += r
            others = np.delete(boxes, j, axis=0)
            if bev_collides(nb, others):
                continue
            sel = inside[j]
            rel = points[sel, :2] - boxes[j, :2]
            points[sel, :2] = _rotate_z(rel, r) + nb[:2]
            points[sel, 2] += t[2]
            boxes[j] = nb
            break
    return points, boxes


def global_transform(points, boxes, opts, rng):
    points, boxes = points.copy(), boxes.copy()
    if opts.flip and rng.random() < 0.5:
        points[:, 1] = -points[:, 1]
        boxes[:, 1] = -boxes[:, 1]
        boxes[:, 6] = -boxes[:, 6]
    a = rng.uniform(-opts.global_rotation, opts.global_rotation)
    points[:, :2] = _rotate_z(points[:, :2].astype(np.float64), a)
    if boxes.shape[0]:
        boxes[:, :2] = _rotate_z(boxes[:, :2], a)
        boxes[:, 6] += a
    s = rng.uniform(*opts.global_scale)
    points[:, :3] *= s
    boxes[:, :6] *= s
    boxes[:, 6] = (boxes[:, 6] + math.pi) % (2 * math.pi) - math.pi
    return points.astype(np.float32), boxes


def augment(points, boxes, names, db, opts, rng, source=None):
    points, boxes, names = gt_sample(points, np.asarray(boxes, np.float64).reshape(-1, 7), names,
                                     db, opts.sample_counts, rng, source)
    points, boxes = object_noise(points, boxes, opts, rng)
    points, boxes = global_transform(points, boxes, opts, rng)
    return points, boxes, names
