"""A seeded random-weight CenterNet3D model file (safetensors with the checkpoint names of
spec §6 and the config in __metadata__["centernet3d.config"]), written with numpy only.

Used by the reference's own checks until `centernet3d random-model` exists; the C++ tool's
files are read the same way. Weight scales keep activations O(1) through the network; the
heatmap head biases start at -2 so that a few hundred pixels pass the 0.1 threshold.
"""

import json

import numpy as np

import config as config_mod
import network
import safetensors_np

SPARSE_WIDTHS = {  # prefix -> (Cin or None for the point features, Cout)
    "middle_encoder.conv0.0": (None, 16), "middle_encoder.conv0.3": (16, 16),
    "middle_encoder.down0.0": (16, 32), "middle_encoder.conv1.0": (32, 32),
    "middle_encoder.conv1.3": (32, 32), "middle_encoder.down1.0": (32, 64),
    "middle_encoder.conv2.0": (64, 64), "middle_encoder.conv2.3": (64, 64),
    "middle_encoder.conv2.6": (64, 64), "middle_encoder.down2.0": (64, 64),
    "middle_encoder.conv3.0": (64, 64), "middle_encoder.conv3.3": (64, 64),
    "middle_encoder.conv3.6": (64, 64), "middle_encoder.down3.0": (64, 64),
}


def _bn(rng, t, prefix, c):
    t[prefix + ".weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
    t[prefix + ".bias"] = rng.normal(0, 0.1, c).astype(np.float32)
    t[prefix + ".running_mean"] = rng.normal(0, 0.1, c).astype(np.float32)
    t[prefix + ".running_var"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
    t[prefix + ".num_batches_tracked"] = np.array(1000, dtype=np.int64)


def _bn_next(prefix):
    head, i = prefix.rsplit(".", 1)
    return f"{head}.{int(i) + 1}"


def head_channels(cfg):
    c = len(cfg.classes)
    if cfg.head == "merge":
        return {"center_pred": c, "reg_pred": 8, "corner_pred": c}
    return {"center_pred": c, "xy_pred": 2, "z_pred": 1, "dim_pred": 3, "dir_pred": 2,
            "corner_pred": c}


def make(cfg, seed, width=128, velocity=False):
    rng = np.random.default_rng(seed)
    t = {}
    D, _, _ = cfg.grid
    for prefix, op, k, s, p, _key in network.SPARSE_LAYERS:
        cin, cout = SPARSE_WIDTHS[prefix]
        cin = cin or cfg.point_features
        ks = (k, k, k) if isinstance(k, int) else k
        fan = cin * int(np.prod(ks))
        t[prefix + ".weight"] = rng.normal(0, np.sqrt(2.0 / fan), (*ks, cin, cout)).astype(np.float32)
        _bn(rng, t, _bn_next(prefix), cout)
        ss = (s, s, s) if isinstance(s, int) else s
        pp = (p, p, p) if isinstance(p, int) else p
        if op == "spconv":
            D = (D + 2 * pp[0] - ks[0]) // ss[0] + 1
    bev = 64 * D
    cin = bev
    for conv, bn in network.BACKBONE_CONVS:
        t[conv + ".weight"] = rng.normal(0, np.sqrt(2.0 / (cin * 9)), (width, cin, 3, 3)).astype(np.float32)
        _bn(rng, t, bn, width)
        cin = width
    # Offsets of a few pixels at most, masks around sigmoid(0) = 0.5.
    t[network.DCN_OFFSET + ".weight"] = rng.normal(0, 0.3 / np.sqrt(width * 9), (27, width, 3, 3)).astype(np.float32)
    t[network.DCN_OFFSET + ".bias"] = rng.normal(0, 0.5, 27).astype(np.float32)
    t[network.DCN + ".weight"] = rng.normal(0, np.sqrt(2.0 / (width * 9)), (width, width, 3, 3)).astype(np.float32)
    t[network.DCN + ".bias"] = rng.normal(0, 0.1, width).astype(np.float32)
    _bn(rng, t, network.DCN_BN, width)
    t[network.DECONV + ".weight"] = rng.normal(0, np.sqrt(2.0 / width), (width, width, 2, 2)).astype(np.float32)
    _bn(rng, t, network.DECONV_BN, width)
    heads = head_channels(cfg)
    if velocity:
        heads["vel_pred"] = 2
    for mod, cout in heads.items():
        p = "bbox_head." + mod
        t[p + ".0.weight"] = rng.normal(0, np.sqrt(2.0 / (width * 9)), (width, width, 3, 3)).astype(np.float32)
        t[p + ".0.bias"] = rng.normal(0, 0.1, width).astype(np.float32)
        t[p + ".2.weight"] = rng.normal(0, np.sqrt(1.0 / width), (cout, width, 1, 1)).astype(np.float32)
        bias = rng.normal(0, 0.1, cout).astype(np.float32)
        if mod in ("center_pred", "corner_pred"):
            bias -= 2.0
        if mod == "dim_pred" or mod == "reg_pred":
            # Sizes around a car's (metres), so KSWarp corners land a few pixels away.
            base = np.array([1.6, 3.9, 1.5] if cfg.box_convention == "code" else [3.9, 1.6, 1.5],
                            np.float32)
            if mod == "dim_pred":
                bias = bias + base
            else:
                bias[3:6] += base
        t[p + ".2.bias"] = bias
    return t


def write(path, cfg_json, seed, width=128, velocity=False):
    cfg = config_mod.parse(cfg_json)
    tensors = make(cfg, seed, width, velocity)
    text = cfg_json if isinstance(cfg_json, str) else json.dumps(cfg_json)
    safetensors_np.write(path, tensors, {config_mod.CONFIG_KEY: text})
    return tensors, cfg
