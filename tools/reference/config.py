"""Model config of a CenterNet3D model file, read from the safetensors `__metadata__` key
`centernet3d.config` (a JSON string).

The runtime's schema (docs/model-format.md, models/*.json) nests the fields under
"voxelization", "network" and "decode"; this reader also accepts them flat (see `_ALIASES`).
The network itself takes every channel width from the tensor shapes; the widths here are only
used to make random models.
"""

import json
import math
from dataclasses import dataclass, field

import numpy as np

CONFIG_KEY = "centernet3d.config"

# canonical name -> accepted keys, first match wins (nested keys with dots).
_ALIASES = {
    "classes": ["classes", "class_names"],
    "point_features": ["voxelization.num_point_features", "num_point_features", "point_features"],
    "point_range": ["voxelization.point_range", "point_range", "point_cloud_range"],
    "voxel_size": ["voxelization.voxel_size", "voxel_size"],
    "max_points_per_voxel": ["voxelization.max_points_per_voxel", "max_points_per_voxel"],
    "max_voxels": ["voxelization.max_voxels", "max_voxels"],
    "encoder_channels": ["network.encoder_channels", "encoder_channels"],
    "backbone_channels": ["network.backbone_channels", "backbone_channels"],
    "head_channels": ["network.head_channels", "head_channels"],
    "head": ["network.head", "head"],
    "velocity": ["network.velocity", "velocity"],
    "batch_norm_eps": ["network.batch_norm_eps", "batch_norm_eps"],
    "leaky_relu_slope": ["network.leaky_relu_slope", "leaky_relu_slope"],
    "kswarp": ["decode.kswarp", "kswarp"],
    "box_convention": ["decode.box_convention", "box_convention"],
    "yaw_offset": ["decode.code_yaw_offset", "code_yaw_offset"],
    "xy_offset": ["decode.xy_offset", "xy_offset"],
    "score_threshold": ["decode.score_threshold", "score_threshold"],
    "top_k": ["decode.top_k", "top_k"],
}


def _lookup(cfg, keys, default=None):
    for key in keys:
        node = cfg
        ok = True
        for part in key.split("."):
            if isinstance(node, dict) and part in node:
                node = node[part]
            else:
                ok = False
                break
        if ok:
            return node
    return default


@dataclass
class ModelConfig:
    classes: list
    point_features: int = 4
    point_range: tuple = (0.0, -40.0, -3.0, 70.4, 40.0, 1.0)
    voxel_size: tuple = (0.05, 0.05, 0.1)
    max_points_per_voxel: int = 5
    max_voxels: int = 40000
    encoder_channels: tuple = (16, 32, 64, 64)
    backbone_channels: int = 128
    head_channels: int = 128
    velocity: bool = False
    batch_norm_eps: float = 1e-3
    leaky_relu_slope: float = 0.01
    head: str = "split"            # split | merge
    kswarp: str = "code"           # paper | code | off
    box_convention: str = "code"   # paper | code
    yaw_offset: bool = False       # code convention only: reproduce the code's KITTI yaw (theta = -r)
    xy_offset: str = "unit"        # unit: dx, dy = sigmoid, in [0, 1); centred: sigmoid - 0.5
    score_threshold: float = 0.1
    top_k: int = 50
    raw: dict = field(default_factory=dict)

    @property
    def grid(self):
        """(D, H, W) of the voxel grid: round((max - min) / size) per axis."""
        pr = np.asarray(self.point_range, dtype=np.float32)
        vs = np.asarray(self.voxel_size, dtype=np.float32)
        wx, hy, dz = (int(round(float(v))) for v in (pr[3:] - pr[:3]) / vs)
        return dz, hy, wx


def _as_bool(v):
    if isinstance(v, str):
        return v.lower() in ("1", "true", "yes", "on", "code")
    return bool(v)


def parse(text):
    cfg = json.loads(text) if isinstance(text, str) else dict(text)
    vals = {}
    for name, keys in _ALIASES.items():
        v = _lookup(cfg, keys)
        if v is not None:
            vals[name] = v
    if "classes" not in vals:
        raise ValueError("model config: no 'classes'")
    mc = ModelConfig(classes=list(vals.pop("classes")), raw=cfg)
    for k, v in vals.items():
        setattr(mc, k, v)
    mc.point_features = int(mc.point_features)
    mc.point_range = tuple(float(v) for v in mc.point_range)
    mc.voxel_size = tuple(float(v) for v in mc.voxel_size)
    mc.max_points_per_voxel = int(mc.max_points_per_voxel)
    mc.max_voxels = int(mc.max_voxels)
    mc.encoder_channels = tuple(int(v) for v in mc.encoder_channels)
    mc.backbone_channels = int(mc.backbone_channels)
    mc.head_channels = int(mc.head_channels)
    mc.velocity = _as_bool(mc.velocity)
    mc.batch_norm_eps = float(mc.batch_norm_eps)
    mc.leaky_relu_slope = float(mc.leaky_relu_slope)
    mc.head = str(mc.head).lower()
    mc.kswarp = str(mc.kswarp).lower()
    mc.box_convention = str(mc.box_convention).lower()
    mc.yaw_offset = _as_bool(mc.yaw_offset)
    mc.xy_offset = str(mc.xy_offset).lower()
    mc.score_threshold = float(mc.score_threshold)
    mc.top_k = int(mc.top_k)
    for name, allowed in (("head", ("split", "merge")), ("kswarp", ("paper", "code", "off")),
                          ("box_convention", ("paper", "code")), ("xy_offset", ("unit", "centred"))):
        if getattr(mc, name) not in allowed:
            raise ValueError(f"model config: {name} = {getattr(mc, name)!r}, expected one of {allowed}")
    if len(mc.point_range) != 6 or len(mc.voxel_size) != 3:
        raise ValueError("model config: point_range needs 6 values, voxel_size 3")
    if not all(math.isfinite(v) and v > 0 for v in mc.voxel_size):
        raise ValueError("model config: voxel_size must be positive")
    return mc
