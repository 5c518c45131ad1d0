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

def sparse_widths(cfg):
    """prefix -> (Cin, Cout) from the config's encoder_channels (stage widths conv0..conv3)."""
    c0, c1, c2, c3 = cfg.encoder_channels
    w = {}
    stage_in = {0: cfg.point_features, 1: c0, 2: c1, 3: c2}
    stage_out = {0: c0, 1: c1, 2: c2, 3: c3}
    for prefix, op, *_ in network.SPARSE_LAYERS:
        name = prefix.split(".")[1]
        s = int(name[-1])
        if op == "subm":
            first = prefix.endswith(".0")
            w[prefix] = (stage_in[s] if first and s == 0 else stage_out[s], stage_out[s])
        else:  # down s: stage s width -> stage s+1 width (down3 keeps conv3's)
            w[prefix] = (stage_out[s], stage_out[min(s + 1, 3)])
    return w


def _bn(rng, t, prefix, c):
    t[prefix + ".weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
    t[prefix + ".bias"] = rng.normal(0, 0.1, c).astype(np.float32)
    t[prefix + ".running_mean"] = rng.normal(0, 0.1, c).astype(np.float32)
    t[prefix + ".running_var"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
    t[prefix + ".num_batches_tracked"] = np.array(1000, dtype=np.int64)


def head_channels(cfg):
    c = len(cfg.classes)
    if cfg.head == "merge":
        return {"center_pred": c, "reg_pred": 8, "corner_pred": c}
    return {"center_pred": c, "xy_pred": 2, "z_pred": 1, "dim_pred": 3, "dir_pred": 2,
            "corner_pred": c}


def make(cfg, seed, width=None, velocity=None):
    rng = np.random.default_rng(seed)
    width = width or cfg.backbone_channels
    hw = cfg.head_channels
    velocity = cfg.velocity if velocity is None else velocity
    widths = sparse_widths(cfg)
    t = {}
    D, _, _ = cfg.grid
    for prefix, op, k, s, p, _key in network.SPARSE_LAYERS:
        cin, cout = widths[prefix]
        ks = (k, k, k) if isinstance(k, int) else k
        fan = cin * int(np.prod(ks))
        t[prefix + ".weight"] = rng.normal(0, np.sqrt(2.0 / fan), (*ks, cin, cout)).astype(np.float32)
        _bn(rng, t, network.bn_prefix(prefix), cout)
        ss = (s, s, s) if isinstance(s, int) else s
        pp = (p, p, p) if isinstance(p, int) else p
        if op == "spconv":
            D = (D + 2 * pp[0] - ks[0]) // ss[0] + 1
    bev = cfg.encoder_channels[3] * D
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
    if velocity and cfg.head == "merge":
        heads["reg_pred"] = 10
    elif velocity:
        heads["vel_pred"] = 2
    for mod, cout in heads.items():
        p = "bbox_head." + mod
        t[p + ".0.weight"] = rng.normal(0, np.sqrt(2.0 / (width * 9)), (hw, width, 3, 3)).astype(np.float32)
        t[p + ".0.bias"] = rng.normal(0, 0.1, hw).astype(np.float32)
        t[p + ".2.weight"] = rng.normal(0, np.sqrt(1.0 / hw), (cout, hw, 1, 1)).astype(np.float32)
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


def write(path, cfg_json, seed, width=None, velocity=None):
    cfg = config_mod.parse(cfg_json)
    tensors = make(cfg, seed, width, velocity)
    text = cfg_json if isinstance(cfg_json, str) else json.dumps(cfg_json)
    safetensors_np.write(path, tensors, {config_mod.CONFIG_KEY: text})
    return tensors, cfg
