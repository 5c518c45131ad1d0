"""Training samples: a real KITTI train frame or a procedural scene, augmented (augment.py),
voxelized like the runtime (the reference's voxelize + mean VFE), with targets (targets.py)."""

import copy
import glob
import os
from dataclasses import dataclass

import numpy as np
import torch

import _path  # noqa: F401
import network as ref
from augment import GtDatabase, augment
from kitti import load_kitti_frame, load_scene, read_split
from targets import TargetMaker

IGNORED_TYPES = ("DontCare",)


@dataclass
class Scene:
    name: str
    points: np.ndarray
    boxes: np.ndarray     # [M, 7] every labelled object but DontCare (Vans too: they move with
    names: list           # their points and block pastes; only cfg.classes get targets)


def scene_of(frame, max_occlusion=3):
    labels = [lb for lb in frame.labels if lb.type not in IGNORED_TYPES and lb.occluded <= max_occlusion]
    boxes = np.array([lb.box for lb in labels], np.float64).reshape(-1, 7)
    return Scene(frame.name, frame.points, boxes, [lb.type for lb in labels])


def kitti_scenes(split="train"):
    return [scene_of(load_kitti_frame(f)) for f in read_split(split)]


def synth_scene(folder, name):
    """The scene `centernet3d synth` wrote as NAME.bin + NAME.txt + NAME_calib.txt. Objects the
    generator labels occlusion 3 (fewer than 5 returns: docs/synthetic-scene.md) get no target:
    nothing in the points says they are there."""
    stem = os.path.join(folder, name)
    return scene_of(load_scene(stem + ".bin", stem + ".txt", stem + "_calib.txt", name), max_occlusion=2)


def synth_scenes(folder):
    """Every scene of synth_scene in folder."""
    return [synth_scene(folder, os.path.basename(b)[:-4])
            for b in sorted(glob.glob(os.path.join(folder, "*.bin")))]


def build_database(scenes, classes):
    db = GtDatabase()
    for s in scenes:
        keep = [i for i, n in enumerate(s.names) if n in classes]
        db.add_frame(s.name, s.points, s.boxes[keep], [s.names[i] for i in keep])
    return db


def output_hw(cfg):
    """The heads' map: the encoder's BEV map upsampled 2x by the transposed conv."""
    import sparse_ops
    _, H, W = sparse_ops.encoder_output_shape(cfg.grid)
    return 2 * H, 2 * W


def map_stride(cfg):
    """Voxels per pixel of the heads' map."""
    return cfg.grid[2] // output_hw(cfg)[1]


def pixel_size(cfg):
    """The heads' map pixel in metres (x, y), as TargetMaker places the targets."""
    stride = map_stride(cfg)
    return stride * cfg.voxel_size[0], stride * cfg.voxel_size[1]


def target_maker(cfg):
    """The targets of cfg's map: sub-pixel peaks for the paper form's KSWarp (docs/training.md)."""
    return TargetMaker(cfg.classes, cfg.point_range, cfg.voxel_size, map_stride(cfg), output_hw(cfg),
                       subpixel_peaks=cfg.kswarp == "paper")


class SampleMaker:
    def __init__(self, cfg, db, opts, max_voxels=16000):
        self.cfg = copy.copy(cfg)
        self.cfg.max_voxels = max_voxels
        self.db = db
        self.opts = opts
        self.targets = target_maker(cfg)
        subpixel = self.targets.subpixel_peaks
        # Found after v11: with unit offsets (sigmoid, [0, 1)) every object whose centre lies in
        # the lower half of its nearest pixel's step had an unreachable target; truncated
        # targets (code form, no KSWarp) are in [0, 1), which centred offsets cannot reach.
        need = "centred" if subpixel else "unit"
        if cfg.xy_offset != need:
            raise ValueError(f"{'paper' if subpixel else 'code-form and no-KSWarp'} targets regress "
                             f"offsets in {'[-0.5, 0.5)' if subpixel else '[0, 1)'}, which "
                             f"decode.xy_offset {cfg.xy_offset!r} cannot reach: set it to {need!r} "
                             "in the model config")

    def __call__(self, scene, rng, train=True):
        pts, boxes, names = scene.points, scene.boxes, scene.names
        if train:
            pts, boxes, names = augment(pts, boxes, names, self.db, self.opts, rng, source=scene.name)
            pts = pts[rng.permutation(pts.shape[0])]   # random points per voxel while training
        voxels, num, coords = ref.voxelize(pts, self.cfg)
        feats = ref.mean_vfe(voxels, num)
        return {"feats": feats, "coords": coords, **self.targets(boxes, names),
                "boxes": boxes, "names": names}


def collate(samples, grid):
    import sparse_ops
    feats = torch.from_numpy(np.concatenate([s["feats"] for s in samples]))
    taps, last, shape = sparse_ops.batch_rulebooks([s["coords"] for s in samples], grid)
    t = {k: torch.from_numpy(np.stack([s[k] for s in samples])) for k in ("center", "corner", "index",
                                                                          "mask", "reg")}
    return feats, taps, last, len(samples), shape, t
