"""Checks of the training pipeline (tools/train) against the reference and against itself.
Run: /usr/bin/python3 tools/reference/tests/run_tests.py tools/train/tests (needs Debian's
python3-torch and python3-torchvision, not spconv)."""

import csv
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
import torch

import _path  # noqa: F401
import config as config_mod
import network as ref
import sparse_ops
from augment import AugmentOptions, GtDatabase, augment
from boxes import bev_collides, bev_iou, points_in_boxes
from model import CenterNet3D, dcnv2_grid_sample
from targets import TargetMaker

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))

SMALL = {"classes": ["Car", "Pedestrian"],
         "voxelization": {"num_point_features": 4, "point_range": [0, -6.4, -3, 12.8, 6.4, 1],
                          "voxel_size": [0.2, 0.2, 0.2], "max_points_per_voxel": 5, "max_voxels": 3000},
         "network": {"encoder_channels": [4, 8, 8, 8], "backbone_channels": 8, "head_channels": 8,
                     "head": "split"},
         "decode": {"kswarp": "paper", "box_convention": "paper", "xy_offset": "centred",
                    "score_threshold": 0.1, "top_k": 50}}


def small_cfg():
    return config_mod.parse(json.dumps(SMALL))


def random_cloud(rng, n, cfg):
    lo, hi = np.array(cfg.point_range[:3]), np.array(cfg.point_range[3:])
    pts = rng.uniform(lo + 0.01, hi - 0.01, size=(n, 3))
    return np.concatenate([pts, rng.uniform(0, 1, (n, 1))], axis=1).astype(np.float32)


def test_dcnv2_grid_sample_matches_reference():
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 5, 7, 9, generator=g, dtype=torch.float64)
    om = torch.randn(2, 27, 7, 9, generator=g, dtype=torch.float64) * 3   # many samples off the map
    w = torch.randn(4, 5, 3, 3, generator=g, dtype=torch.float64)
    b = torch.randn(4, generator=g, dtype=torch.float64)
    err = (dcnv2_grid_sample(x, om, w, b) - ref.dcnv2(x, om, w, b)).abs().max().item()
    assert err < 1e-10, err   # float64: only summation order differs


def test_batched_sparse_conv_matches_numpy_reference():
    rng = np.random.default_rng(5)
    grid = (9, 13, 11)
    coords = [np.unique(rng.integers(0, grid, size=(n, 3)), axis=0) for n in (150, 40)]
    coords = [c[rng.permutation(len(c))] for c in coords]
    taps, last, shape = sparse_ops.batch_rulebooks(coords, grid)
    feats = [rng.standard_normal((len(c), 3)) for c in coords]
    w = rng.standard_normal((3, 3, 3, 3, 6))
    got = sparse_ops.sparse_conv(torch.from_numpy(np.concatenate(feats)), taps["subm0"],
                                 torch.from_numpy(w)).numpy()
    base = 0
    for c, f in zip(coords, feats):
        _, want = ref.sparse_conv_numpy(c, f, grid, w, 3, 1, 1, True)
        np.testing.assert_allclose(got[base:base + len(c)], want, rtol=1e-12, atol=1e-12)
        base += len(c)


def test_bev_layout_is_channel_times_depth_plus_d():
    feats = torch.arange(2 * 3, dtype=torch.float32).reshape(2, 3)   # 2 sites, 3 channels
    coords = torch.tensor([[0, 1, 2, 3], [1, 0, 0, 0]])
    bev = sparse_ops.to_bev_batch(feats, coords, 2, (2, 4, 5))
    assert bev.shape == (2, 6, 4, 5)
    assert bev[0, 0 * 2 + 1, 2, 3] == 0 and bev[0, 2 * 2 + 1, 2, 3] == 2
    assert bev[1, 1 * 2 + 0, 0, 0] == 4 and bev.abs().sum() == 0 + 1 + 2 + 3 + 4 + 5


def test_targets_decode_back_to_the_boxes():
    """Heads equal to the targets, decoded by the reference's paper-form KSWarp and decoder,
    give back every box."""
    cfg = small_cfg()
    cfg.voxel_size = (0.1, 0.1, 0.2)
    H, W = 32, 32      # 12.8 m / (0.1 m * 4)
    tm = TargetMaker(cfg.classes, cfg.point_range, cfg.voxel_size, 4, (H, W), subpixel_peaks=True)
    boxes = np.array([[4.3, -2.1, -0.9, 3.9, 1.6, 1.5, 0.4], [9.7, 2.6, -0.8, 0.8, 0.6, 1.7, -2.5]])
    t = tm(boxes, ["Car", "Pedestrian"])
    reg = np.zeros((8, H, W), np.float32)
    for k in range(int(t["mask"].sum())):
        r, c = divmod(int(t["index"][k]), W)
        reg[:, r, c] = t["reg"][k]
    heads = {"center": torch.from_numpy(t["center"]), "corner": torch.from_numpy(t["corner"]),
             "xy": torch.from_numpy(reg[0:2]), "z": torch.from_numpy(reg[2:3]),
             "dim": torch.from_numpy(reg[3:6]), "dir": torch.from_numpy(reg[6:8])}
    conf = ref.kswarp(heads, cfg, 4)
    for k, (box, name) in enumerate(zip(boxes, ["Car", "Pedestrian"])):
        # The box regressed at the object's center pixel: a confident KSWarp read there, and
        # decoded alone (other pixels regress zero-size boxes here) it is the labelled box.
        cls = cfg.classes.index(name)
        r, c = divmod(int(t["index"][k]), W)
        assert conf[cls, r, c] > 0.3, conf[cls, r, c]
        only = torch.zeros_like(conf)
        only[cls, r, c] = conf[cls, r, c]
        (got,) = ref.decode(heads, only, cfg, 4)
        np.testing.assert_allclose([got[k] for k in ("x", "y", "z", "l", "w", "h")], box[:6], atol=1e-4)
        assert abs(ref.wrap_angle(got["yaw"] - box[6])) < 1e-4


def test_offset_targets_are_in_the_range_of_the_offset_activation():
    """The sub-pixel targets' offsets (nearest pixel) lie in [-0.5, 0.5): the centred offset
    activation (sigmoid - 0.5) covers them, the spec's sigmoid ([0, 1)) misses the lower half, so
    the pipeline refuses a paper-form config with unit offsets (what v1-v11 trained against)."""
    import data
    cfg = small_cfg()
    H, W = 16, 16
    tm = TargetMaker(cfg.classes, cfg.point_range, cfg.voxel_size, 4, (H, W), subpixel_peaks=True)
    rng = np.random.default_rng(3)
    boxes = np.c_[rng.uniform(0.5, 12.3, 200), rng.uniform(-6, 6, 200), np.full(200, -0.9),
                  np.full(200, 1.0), np.full(200, 1.0), np.full(200, 1.5), rng.uniform(-3, 3, 200)]
    offsets = np.concatenate([tm(b[None], ["Car"])["reg"][:1, :2] for b in boxes])
    assert offsets.min() >= -0.5 and offsets.max() < 0.5 and (offsets < 0).mean() > 0.3
    net = ref.Network.__new__(ref.Network)
    net.cfg = cfg
    logits = torch.linspace(-30, 30, 101)
    centred = net.xy_offset(logits)
    assert abs(float(centred.min()) + 0.5) < 1e-6 and abs(float(centred.max()) - 0.5) < 1e-6
    cfg.xy_offset = "unit"
    assert abs(float(net.xy_offset(logits).min())) < 1e-6 and float(net.xy_offset(logits).min()) >= 0
    try:
        data.SampleMaker(cfg, GtDatabase(), AugmentOptions(sample_counts={}))
    except ValueError as e:
        assert "xy_offset" in str(e)
    else:
        raise AssertionError("a paper-form config with unit offsets was accepted")


def _smooth_heads(t, H, W):
    """Heads equal to the targets of one object whose regression maps hold its values everywhere:
    what a smooth network regresses near an object, since only the positive pixel is trained."""
    reg = np.broadcast_to(t["reg"][0][:, None, None], (8, H, W)).astype(np.float32)
    return {"center": torch.from_numpy(t["center"]), "corner": torch.from_numpy(t["corner"]),
            "xy": torch.from_numpy(reg[0:2].copy()), "z": torch.from_numpy(reg[2:3].copy()),
            "dim": torch.from_numpy(reg[3:6].copy()), "dir": torch.from_numpy(reg[6:8].copy())}


def test_paper_kswarp_peaks_at_the_positive_pixel_with_subpixel_targets():
    """The paper's KSWarp samples the heatmaps at the regressed sub-pixel keypoints. With peaks
    drawn at the exact keypoints its 3x3 peak is the positive pixel, so the decoded box is the
    label; with integer peaks (spec §3) and offsets above 0.5 the pixel one left / above wins and
    the box lands a cell (0.4 m here) off in x: the bias measured on the first trained models."""
    cfg = small_cfg()
    cfg.voxel_size = (0.1, 0.1, 0.2)
    cfg.score_threshold = 0.1
    H, W = 32, 32
    box = np.array([[4.28, -2.12, -0.9, 3.9, 1.6, 1.5, 0.3]])   # pixel (10.7, 19.7)
    errors = {}
    for subpixel in (True, False):
        tm = TargetMaker(cfg.classes, cfg.point_range, cfg.voxel_size, 4, (H, W), subpixel_peaks=subpixel)
        t = tm(box, ["Car"])
        heads = _smooth_heads(t, H, W)
        got = ref.decode(heads, ref.kswarp(heads, cfg, 4), cfg, 4)[0]
        errors[subpixel] = max(abs(got["x"] - box[0, 0]), abs(got["y"] - box[0, 1]))
    assert errors[True] < 1e-4, errors
    assert abs(errors[False] - 0.4) < 1e-3, errors


def test_augment_keeps_points_with_their_boxes():
    cfg = small_cfg()
    rng = np.random.default_rng(7)
    pts = random_cloud(rng, 4000, cfg)
    boxes = np.array([[4.0, 0.0, -1.0, 3.9, 1.6, 1.5, 0.3]])
    inside = points_in_boxes(pts, boxes)[0]
    db = GtDatabase()
    db.add_frame("other", pts, np.array([[9.0, 3.0, -1.0, 3.9, 1.6, 1.5, 1.0]]), ["Car"])
    p, b, n = augment(pts, boxes, ["Car"], db, AugmentOptions(), np.random.default_rng(1), source="me")
    assert n == ["Car", "Car"]
    assert points_in_boxes(p, b[:1])[0].sum() >= inside.sum()
    assert not bev_collides(b[0], b[1:])
    p2, b2, _ = augment(pts, boxes, ["Car"], db, AugmentOptions(), np.random.default_rng(1), source="me")
    assert np.array_equal(p, p2) and np.array_equal(b, b2)   # seeded: repeatable


def test_bev_iou():
    a = np.array([0, 0, 0, 4, 2, 1, 0.0])
    assert abs(bev_iou(a, a) - 1) < 1e-12
    assert abs(bev_iou(a, a + np.array([2, 0, 0, 0, 0, 0, 0])) - 1 / 3) < 1e-12
    rot = a + np.array([0, 0, 0, 0, 0, 0, math.pi / 2])
    assert abs(bev_iou(a, rot) - 4 / 12) < 1e-12


def test_box_corner_loss_measures_the_box_in_metres():
    """Zero for the same box and for the same box with its heading turned by pi; a shift of the
    centre by d metres moves every corner by d; a length error e moves each corner by e / 2; a
    heading pair of any length counts by its direction only."""
    from losses import box_corner_loss, box_corners_3d
    pixel = (0.4, 0.5)
    t = torch.tensor([[[0.2, -0.3, -0.9, 3.9, 1.6, 1.5, math.cos(0.4), math.sin(0.4)]]], dtype=torch.float64)
    mask = torch.ones(1, 1, dtype=torch.float64)

    def loss(pred):
        return box_corner_loss(pred, t, mask, pixel).item()

    assert abs(loss(t)) < 1e-12
    flipped = t.clone()
    flipped[..., 6:8] *= -1
    assert abs(loss(flipped)) < 1e-12
    longer = t.clone()
    longer[..., 6:8] *= 3.0
    assert abs(loss(longer)) < 1e-12
    shifted = t.clone()
    shifted[..., 0] += 0.25            # pixels: 0.1 m in x
    shifted[..., 2] += 0.05
    assert abs(loss(shifted) - 0.15) < 1e-12
    stretched = t.clone()
    stretched[..., 3] += 0.3           # 0.15 m along the heading: |dx| + |dy| per corner
    assert abs(loss(stretched) - 0.15 * (math.cos(0.4) + math.sin(0.4))) < 1e-12
    corners = box_corners_3d(t, pixel)[0, 0]
    assert torch.allclose(corners.mean(0), torch.tensor([0.08, -0.15, -0.9], dtype=torch.float64))
    assert torch.allclose(corners[:, 2].max() - corners[:, 2].min(), torch.tensor(1.5, dtype=torch.float64))
    # Masked-out slots count for nothing.
    two = torch.cat([t, t], dim=1)
    junk = torch.cat([shifted, t * 5], dim=1)
    assert abs(box_corner_loss(junk, two, torch.tensor([[1.0, 0.0]], dtype=torch.float64), pixel).item()
               - 0.15) < 1e-9


def test_training_steps_lower_the_loss_and_checkpoint_converts():
    """A few AdamW steps on one fixed sample lower its loss; the checkpoint converts into a
    model file with exactly the tensors (names and shapes) of the reference's random model."""
    import data
    import train
    from losses import total_loss
    import random_model
    import safetensors_np

    torch.manual_seed(0)
    cfg = small_cfg()
    model = train.make_model(cfg)
    rng = np.random.default_rng(2)
    pts = random_cloud(rng, 3000, cfg)
    scene = data.Scene("s", pts, np.array([[5.0, 1.0, -1.0, 3.9, 1.6, 1.5, 0.2]]), ["Car"])
    maker = data.SampleMaker(cfg, GtDatabase(), AugmentOptions(sample_counts={}))
    batch = data.collate([maker(scene, rng, train=False)] * 2, cfg.grid)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(8):
        loss, _ = total_loss(model(*batch[:5]), batch[5])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0], losses
    # --reg-weight scales exactly the regression terms, not the heatmaps'.
    with torch.no_grad():
        heads = model(*batch[:5])
        _, plain = total_loss(heads, batch[5])
        _, scaled = total_loss(heads, batch[5], reg_weight=2.5)
    assert plain.keys() == scaled.keys()
    for name in plain:
        factor = 1.0 if name in ("center", "corner") else 2.5
        assert torch.allclose(scaled[name], factor * plain[name], rtol=1e-6, atol=0), name
    # --corner3d-weight adds exactly one term and changes none of the others.
    with torch.no_grad():
        _, with_corners = total_loss(heads, batch[5], corner3d_weight=0.5, pixel_size=data.pixel_size(cfg))
    assert with_corners.keys() == plain.keys() | {"corners3d"}
    assert with_corners["corners3d"].item() > 0
    for name in plain:
        assert torch.equal(with_corners[name], plain[name]), name
    with tempfile.TemporaryDirectory() as d:
        ck = os.path.join(d, "c.pth")
        torch.save({"meta": {"CLASSES": cfg.classes}, "state_dict": model.state_dict(),
                    "optimizer": opt.state_dict()}, ck)
        cfg_path = os.path.join(d, "cfg.json")
        json.dump(SMALL, open(cfg_path, "w"))
        out = os.path.join(d, "m.safetensors")
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "convert_checkpoint.py"), ck, out,
                        "--config", cfg_path], check=True, capture_output=True)
        got, _ = safetensors_np.read(out)
        want = random_model.make(cfg, 0)
        assert {k: v.shape for k, v in got.items()} == {k: v.shape for k, v in want.items()}
        for k, v in model.state_dict().items():
            np.testing.assert_array_equal(got[k], v.numpy())
        # --init takes the model file as well as the checkpoint: the same weights, every tensor.
        from_model, from_checkpoint = train.initial_weights(out), train.initial_weights(ck)
        assert from_model.keys() == from_checkpoint.keys() == model.state_dict().keys()
        for k, v in from_checkpoint.items():
            assert from_model[k].dtype == v.dtype, k
            assert torch.equal(from_model[k], v), k
        fresh = train.make_model(cfg)
        fresh.load_state_dict(from_model)
        for k, v in fresh.state_dict().items():
            assert torch.equal(v, model.state_dict()[k]), k


def test_head_refit_reproduces_the_branches_and_writes_only_what_it_fits():
    """head_refit.py's copy of a head branch gives the reference network's outputs at the centre
    of each window (else it refuses to fit), and the file it writes differs from its input only
    in the fitted tensors (dim_pred.2: only the height row), with decode.xy_offset switched."""
    import head_refit
    import random_model
    import safetensors_np
    from convert_checkpoint import CONFIG_KEY, write_safetensors

    unit = json.loads(json.dumps(SMALL))
    unit["decode"]["xy_offset"] = "unit"
    cfg = config_mod.parse(unit)
    tensors = random_model.make(cfg, 4)
    net = ref.Network.__new__(ref.Network)   # the heads only: no spconv encoder
    net.cfg, net.head_specs = cfg, ref.SPLIT_HEADS
    net.w = {k: torch.from_numpy(v) for k, v in tensors.items() if v.dtype != np.int64}
    rng = np.random.default_rng(5)
    n, C = 120, cfg.backbone_channels
    windows = rng.normal(0, 1, (n, C, 5, 5)).astype(np.float32)
    with torch.no_grad():
        heads = net.heads(torch.from_numpy(windows))
    runtime = np.concatenate([heads[k][:, :, 2, 2].numpy() for k in ("xy", "z", "dim", "dir")], 1)
    pixels = rng.integers(1, 15, (n, 2))
    px, py = 0.8, 0.8   # small_cfg: 0.2 m voxels, stride 4
    offsets = rng.uniform(-0.5, 0.5, (n, 2))
    boxes = np.c_[(pixels[:, 0] + offsets[:, 0]) * px + cfg.point_range[0],
                  (pixels[:, 1] + offsets[:, 1]) * py + cfg.point_range[1], rng.uniform(-1.2, -0.6, n),
                  rng.uniform(3.5, 4.5, n), rng.uniform(1.5, 1.8, n), rng.uniform(1.4, 1.7, n),
                  rng.uniform(-3, 3, n)]
    with tempfile.TemporaryDirectory() as d:
        model = os.path.join(d, "m.safetensors")
        write_safetensors(model, tensors, {CONFIG_KEY: json.dumps(unit, sort_keys=True)})
        features = os.path.join(d, "f.npz")
        np.savez(features, windows=windows, boxes=boxes, runtime=runtime.astype(np.float32),
                 scenes=np.array([str(1 + i % 10) for i in range(n)]), pixels=pixels, model=model,
                 model_sha256=safetensors_np.file_sha256(model))
        for fit, offsets, moved in (
                (["xy"], "centred", {"bbox_head.xy_pred.2.weight", "bbox_head.xy_pred.2.bias"}),
                (["vertical"], "unit", {"bbox_head.z_pred.2.weight", "bbox_head.z_pred.2.bias",
                                        "bbox_head.dim_pred.2.weight", "bbox_head.dim_pred.2.bias"})):
            out = os.path.join(d, "out.safetensors")
            head_refit.main(["--model", model, "--features", features, "--val-from", "9", "--epochs", "2",
                             "--threads", "1", "--fit", *fit, "--cli", "", "--out", out]
                            + (["--xy-offset", offsets] if offsets != "unit" else []))
            got, meta = safetensors_np.read(out)
            assert json.loads(meta[CONFIG_KEY])["decode"].get("xy_offset", "unit") == offsets
            assert got.keys() == tensors.keys()
            changed = {k for k in got if not np.array_equal(got[k], tensors[k])}
            assert changed == moved, changed
            dim_w = got["bbox_head.dim_pred.2.weight"]
            np.testing.assert_array_equal(dim_w[:2], tensors["bbox_head.dim_pred.2.weight"][:2])
        # Moving the offsets without refitting them would shift every box: refused.
        try:
            head_refit.main(["--model", model, "--features", features, "--val-from", "9", "--cli", "",
                             "--fit", "vertical", "--xy-offset", "centred", "--out", out])
        except SystemExit as e:
            assert "--fit xy" in str(e)
        else:
            raise AssertionError("an offset change without the offset layer's refit was accepted")
        # Features that are not the model's own outputs are refused.
        bad = os.path.join(d, "bad.npz")
        np.savez(bad, windows=windows, boxes=boxes, runtime=(runtime + 0.01).astype(np.float32),
                 scenes=np.array([str(1 + i % 10) for i in range(n)]), pixels=pixels, model=model,
                 model_sha256=safetensors_np.file_sha256(model))
        try:
            head_refit.main(["--model", model, "--features", bad, "--val-from", "9", "--cli", "",
                             "--out", os.path.join(d, "x.safetensors")])
        except SystemExit as e:
            assert "does not reproduce" in str(e)
        else:
            raise AssertionError("features of another model were fitted")


def test_resumed_run_continues_exactly():
    """2 iterations, stop, resume to 4 == 4 iterations in one go (same seed): the samples come
    from (seed, iteration) and the checkpoint carries the optimizer and the schedule."""
    import kitti
    import train
    if not os.path.isdir(os.path.join(kitti.shared_kitti_dir(), "velodyne_reduced")):
        print("skip: no shared KITTI frames")
        return
    with tempfile.TemporaryDirectory() as d:
        cfg_path = os.path.join(d, "cfg.json")
        small = json.loads(json.dumps(SMALL))
        small["classes"] = ["Car"]
        small["voxelization"]["point_range"] = [0, -12.8, -3, 25.6, 12.8, 1]
        json.dump(small, open(cfg_path, "w"))
        common = ["--config", cfg_path, "--iters", "4", "--seed", "3", "--threads", "1",
                  "--checkpoint-every", "2"]
        train.main(common + ["--out", os.path.join(d, "a"), "--stop-at", "2"])
        train.main(common + ["--out", os.path.join(d, "a")])
        train.main(common + ["--out", os.path.join(d, "b")])
        a = torch.load(os.path.join(d, "a", "latest.pth"))
        b = torch.load(os.path.join(d, "b", "latest.pth"))
        assert a["meta"]["iter"] == b["meta"]["iter"] == 4
        for k, v in b["state_dict"].items():
            assert torch.equal(a["state_dict"][k], v), k
        losses = [[row["loss"] for row in csv.DictReader(open(os.path.join(d, run, "log.csv")))]
                  for run in ("a", "b")]
        assert len(losses[0]) == 4 and losses[0] == losses[1], losses   # the log continues too


def test_box_errors_what_if_edits_keep_what_they_should():
    """box_errors.py's height edit takes the label's height about the detection's own centre;
    the vertical edit takes the label's bottom and height; the others copy their columns only."""
    import box_errors
    det = "Car 0 0 0 0 0 10 10 1.40 1.60 3.90 2.00 1.70 20.00 0.10 0.9".split()
    gt = "Car 0 0 0 0 0 10 10 1.60 1.70 4.10 2.30 1.80 20.50 0.20".split()
    edits = dict(box_errors.WHAT_IF)
    h = list(det)
    edits["height (centre kept)"](h, gt)
    assert h[8] == "1.60" and abs((float(h[12]) - 0.8) - (1.70 - 0.7)) < 1e-9
    assert h[:8] + h[9:12] + h[13:] == det[:8] + det[9:12] + det[13:]
    v = list(det)
    edits["height and centre height"](v, gt)
    assert (v[8], v[12]) == ("1.60", "1.80") and v[11] == det[11] and v[15] == det[15]
    xy = list(det)
    edits["centre x, y"](xy, gt)
    assert (xy[11], xy[12], xy[13]) == ("2.30", "1.70", "20.50")
