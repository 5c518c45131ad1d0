"""Whole-network checks: BEV channel order, transposed-conv weight layout, and one run of a small
random model (every dump tensor present with its shape, deterministic, boxes well formed)."""

import json
import os

import _path  # noqa: F401
import numpy as np
import torch
import torch.nn.functional as F

import spconv.pytorch as spconv

import config
import network
import random_model

HERE = os.path.dirname(os.path.abspath(__file__))


def test_bev_channel_is_c_times_d_plus_d():
    C, D, H, W = 3, 2, 4, 5
    idx = torch.tensor([[0, 1, 2, 3], [0, 0, 1, 4]], dtype=torch.int32)   # (b, z, y, x)
    f = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    bev = network.to_bev(spconv.SparseConvTensor(f, idx, [D, H, W], 1))
    assert bev.shape == (C * D, H, W)
    for (b, z, y, x), feat in zip(idx.tolist(), f):
        for c in range(C):
            assert bev[c * D + z, y, x] == feat[c]
    assert float(bev.abs().sum()) == float(f.sum())   # every other cell exactly 0


def test_transposed_conv_weight_is_cin_cout_2_2():
    # One input pixel at (1, 2) of channel ci: output block rows 2..3, cols 4..5 of channel co is
    # x * W[ci, co] (checkpoint layout [Cin, Cout, 2, 2], stride 2, no padding).
    rng = np.random.default_rng(0)
    w = torch.from_numpy(rng.normal(size=(3, 2, 2, 2)).astype(np.float32))
    x = torch.zeros(1, 3, 3, 4)
    x[0, 1, 1, 2] = 2.0
    y = F.conv_transpose2d(x, w, stride=2)[0]
    assert y.shape == (2, 6, 8)
    assert torch.allclose(y[:, 2:4, 4:6], 2.0 * w[1])
    assert float(y.abs().sum()) == float((2.0 * w[1]).abs().sum())


def _points(seed=0):
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(0, 25, 6000), rng.uniform(-12, 12, 6000), rng.normal(-1.7, 0.02, 6000),
                   rng.uniform(0, 1, 6000)]
    car = np.c_[rng.uniform(10, 14, 1500), rng.uniform(2, 4, 1500), rng.uniform(-1.7, -0.2, 1500),
                rng.uniform(0, 1, 1500)]
    return np.concatenate([ground, car]).astype(np.float32)


def test_small_model_end_to_end():
    torch.set_num_threads(2)
    for name in ("small-merge-paper", "small-split-code"):
        with open(os.path.join(HERE, "..", "configs", name + ".json")) as f:
            text = f.read()
        cfg = config.parse(text)
        tensors = random_model.make(cfg, seed=5)
        pts = _points()
        boxes, dump, tm = network.run(pts, tensors, cfg)
        boxes2, dump2, _ = network.run(pts, tensors, cfg)
        D, H, W = cfg.grid
        h, w = H // 4, W // 4
        C = len(cfg.classes)
        n = dump["voxel_features"].shape[0]
        want = {"voxel_features": (n, 4), "voxel_coords": (n, 4),
                "bev": (cfg.encoder_channels[3] * 2, H // 8, W // 8),
                "backbone": (cfg.backbone_channels, h, w), "center": (C, h, w), "corner": (C, h, w),
                "confidence": (C, h, w)}
        want.update({"reg": (10, h, w)} if cfg.head == "merge" else
                    {"xy": (2, h, w), "z": (1, h, w), "dim": (3, h, w), "dir": (2, h, w)})
        assert {k: v.shape for k, v in dump.items()} == want, {k: v.shape for k, v in dump.items()}
        assert all(v.dtype == np.float32 for v in dump.values())
        for k in dump:
            assert np.array_equal(dump[k], dump2[k]), k
        assert json.dumps(boxes) == json.dumps(boxes2)
        assert 0 < len(boxes) <= cfg.top_k
        scores = [b["score"] for b in boxes]
        assert scores == sorted(scores, reverse=True) and min(scores) > cfg.score_threshold
        for b in boxes:
            assert set(b) >= {"class", "score", "x", "y", "z", "l", "w", "h", "yaw"}
            assert -np.pi <= b["yaw"] < np.pi
            assert cfg.point_range[0] <= b["x"] <= cfg.point_range[3]
        conf = dump["confidence"]
        if cfg.kswarp == "code":
            assert conf.max() <= 2 and conf.min() >= 0
        stages = {"voxelize", "sparse_encoder", "backbone", "heads", "decode", "total"}
        assert set(tm) == stages | {s + "_cpu" for s in stages}


def test_spconv_encoder_matches_numpy_encoder():
    # The whole 14-layer encoder (spconv, as network.Network runs it) against the float64 numpy
    # sparse conv chain, three calls in a row (the first calls are where 2-thread spconv failed).
    torch.set_num_threads(2)
    with open(os.path.join(HERE, "..", "configs", "small-split-code.json")) as f:
        cfg = config.parse(f.read())
    tensors = random_model.make(cfg, seed=5)
    vox, num, coords = network.voxelize(_points(), cfg)
    feats = network.mean_vfe(vox, num)
    want = network.sparse_encoder_numpy(coords, feats, tensors, cfg)
    net = network.Network(tensors, cfg)
    with torch.no_grad():
        for _ in range(3):
            got = net.sparse_encoder(feats, coords).numpy()
            assert got.shape == want.shape
            assert np.abs(got - want).max() <= 1e-5 * np.abs(want).max(), np.abs(got - want).max()


def test_spconv_encoder_matches_numpy_encoder_on_a_real_frame():
    # Full KITTI grid (40 x 1600 x 1408), reduced frame 000000 (16,825 voxels), if present.
    frame = os.path.join(HERE, "..", "..", "..", "..", "shared", "data", "kitti", "training",
                         "velodyne_reduced", "000000.bin")
    if not os.path.exists(frame):
        print("skipped: no KITTI frame at", frame)
        return
    torch.set_num_threads(2)
    with open(os.path.join(HERE, "..", "..", "..", "models", "kitti-car-code.json")) as f:
        cfg = config.parse(f.read())
    tensors = random_model.make(cfg, seed=1)
    pts = np.fromfile(frame, "<f4").reshape(-1, 4)
    vox, num, coords = network.voxelize(pts, cfg)
    feats = network.mean_vfe(vox, num)
    want = network.sparse_encoder_numpy(coords, feats, tensors, cfg)
    with torch.no_grad():
        got = network.Network(tensors, cfg).sparse_encoder(feats, coords).numpy()
    assert got.shape == (128, 200, 176)
    assert np.array_equal(got != 0, want != 0)
    assert np.abs(got - want).max() <= 1e-5 * np.abs(want).max()
