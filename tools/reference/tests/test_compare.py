"""compare.py's paper-form accounting: the condition number of the confidence with respect to the
direction pair against finite differences, where it is large, and which mismatches it excuses."""

import _path  # noqa: F401
import numpy as np
import torch

import compare
import config
import network

H, W = 100, 128   # 1 pixel = 7.8e-5 of the map, under compare.BOUNDARY_SHARE


def _cfg():
    # R = 1: voxel 0.5 m, a W x H grid of 1 cell in z.
    return config.parse(dict(classes=["a", "b"], kswarp="paper", box_convention="paper",
                             point_range=[0, 0, -1, W / 2, H / 2, 1], voxel_size=[0.5, 0.5, 2.0]))


def _dump(seed=0):
    """Random heads on an H x W map (smooth heatmaps, boxes of a few pixels), plus their
    confidence: the layout of a reference dump."""
    g = torch.Generator().manual_seed(seed)
    smooth = torch.nn.functional.avg_pool2d(torch.rand(2, H + 4, W + 4, generator=g)[None], 5, 1)[0]
    heads = {"center": smooth * 0.8, "corner": torch.rand(2, H, W, generator=g) * 0.5,
             "xy": torch.rand(2, H, W, generator=g), "z": torch.zeros(1, H, W),
             "dim": 2.0 + 2.0 * torch.rand(3, H, W, generator=g),
             "dir": torch.tanh(torch.randn(2, H, W, generator=g))}
    dump = {k: v.numpy().astype(np.float32) for k, v in heads.items()}
    dump["confidence"] = compare.kswarp_of(dump, _cfg(), 1)
    return dump


def test_condition_number_equals_finite_differences():
    cfg, dump = _cfg(), _dump()
    kappa = compare.paper_dir_condition(dump, cfg, 1)
    # Central differences in float64 of every pixel's confidence in cos and in sin (a pixel's
    # confidence depends on its own direction pair only, so one shift of the whole map does).
    heads = {k: torch.from_numpy(v.astype(np.float64)) for k, v in dump.items() if k != "confidence"}
    h, fd = 1e-6, []
    for ch in (0, 1):
        plus, minus = dict(heads), dict(heads)
        plus["dir"], minus["dir"] = heads["dir"].clone(), heads["dir"].clone()
        plus["dir"][ch] += h
        minus["dir"][ch] -= h
        fd.append(((network.kswarp(plus, cfg, 1) - network.kswarp(minus, cfg, 1)) / (2 * h)).abs())
    expect = (fd[0] + fd[1]).max(dim=0).values.numpy()
    expect *= np.abs(dump["dir"]).max() / np.abs(dump["confidence"]).max()
    # Equal away from the bilinear kernel's kinks (a corner on an integer line), i.e. nearly
    # everywhere: 1 % on 98 % of the pixels.
    close = np.abs(kappa - expect) <= 1e-2 * np.maximum(expect, 1e-3)
    assert close.mean() > 0.98, close.mean()


def test_condition_number_is_large_where_the_direction_pair_is_short():
    cfg, dump = _cfg(), _dump()
    base = compare.paper_dir_condition(dump, cfg, 1)
    short = {k: v.copy() for k, v in dump.items()}
    short["dir"][:, 10, 12] *= 1e-3          # same heading, 1000 x shorter pair
    kappa = compare.paper_dir_condition(short, cfg, 1)
    assert kappa[10, 12] > 500 * base[10, 12], (kappa[10, 12], base[10, 12])
    others = np.ones((H, W), bool)
    others[10, 12] = False
    assert np.allclose(kappa[others], base[others], rtol=1e-5, atol=0)
    assert compare.ill_conditioned_pixels(short, cfg, 1)[10, 12]
    zero = {k: v.copy() for k, v in dump.items()}
    zero["dir"][:, 3, 4] = 0.0               # atan2(0, 0): no derivative, flagged
    assert compare.ill_conditioned_pixels(zero, cfg, 1)[3, 4]


def _rows(ref, got):
    ok, rows = compare.compare_tensors(ref, got, _cfg())
    return ok, next(r for r in rows if r["tensor"] == "confidence")


def test_only_ill_conditioned_mismatches_whose_kswarp_agrees_are_excused():
    cfg, ref = _cfg(), _dump()
    ref["dir"][:, 10, 12] *= 1e-3
    ref["confidence"] = compare.kswarp_of(ref, cfg, 1)
    assert compare.ill_conditioned_pixels(ref, cfg, 1)[10, 12]
    tol = compare.REL * np.abs(ref["confidence"]).max()

    # A rounding-size change of the direction at the ill-conditioned pixel, confidence recomputed
    # from it: a large confidence difference there, excused.
    got = {k: v.copy() for k, v in ref.items()}
    got["dir"][0, 10, 12] += np.float32(compare.DIR_ERROR * np.abs(ref["dir"]).max())
    got["confidence"] = compare.kswarp_of(got, cfg, 1)
    assert np.abs(got["confidence"] - ref["confidence"])[:, 10, 12].max() > tol
    ok, row = _rows(ref, got)
    assert ok and row["excused_pixels"] == 1 and row["other_mismatched_pixels"] == 0, row

    # The same pixel with a confidence its own heads do not give: fails.
    bad = {k: v.copy() for k, v in ref.items()}
    bad["confidence"][0, 10, 12] += 3 * tol
    ok, row = _rows(ref, bad)
    assert not ok and row["ratio_kswarp_on_runtime_heads"] > compare.REL, row

    # A mismatch on a well-conditioned pixel: fails, counted as not excused.
    well = np.argwhere(~compare.ill_conditioned_pixels(ref, cfg, 1))[0]
    other = {k: v.copy() for k, v in ref.items()}
    other["xy"][0, well[0], well[1]] += 0.05
    other["confidence"] = compare.kswarp_of(other, cfg, 1)
    assert np.abs(other["confidence"] - ref["confidence"]).max() > tol
    ok, row = _rows(ref, other)
    assert not ok and row["other_mismatched_pixels"] == 1, row


def test_boxes_may_swap_only_within_the_score_tolerance():
    cfg = _cfg()
    conf = np.zeros((2, H, W), np.float32)
    conf[0, 10, 10], conf[0, 20, 20], conf[1, 30, 30], conf[1, 40, 40] = 0.5, 0.40004, 0.4, 0.3

    def box(cl, row, col):
        return {"class": cfg.classes[cl], "score": float(conf[cl, row, col]), "x": col * 0.5 + 0.1,
                "y": row * 0.5 + 0.1, "z": 0.0, "l": 1.0, "w": 1.0, "h": 1.0, "yaw": 0.0,
                "cell": {"class": cl, "row": row, "col": col}}
    ref = [box(0, 10, 10), box(0, 20, 20), box(1, 30, 30)]          # top 3 of the 4 peaks
    ok, info = compare.compare_boxes(ref, list(ref), cfg, 1, conf)
    assert ok and info["tied"] == 0
    swapped = [ref[0], ref[2], ref[1]]                                 # 0.4 and 0.40004: a tie
    ok, info = compare.compare_boxes(ref, swapped, cfg, 1, conf)
    assert ok and info["tied"] == 2, info
    assert not compare.compare_boxes(ref, swapped, cfg, 1)[0]          # strict without the map
    far = [ref[1], ref[0], ref[2]]                                     # 0.5 and 0.40004: no tie
    assert not compare.compare_boxes(ref, far, cfg, 1, conf)[0]
    cut = [ref[0], ref[1], box(1, 40, 40)]                             # 0.3 for 0.4 at the cut
    assert not compare.compare_boxes(ref, cut, cfg, 1, conf)[0]
    conf[1, 40, 40] = 0.39995                                          # now within 1e-4: a tie
    ok, info = compare.compare_boxes(ref, [ref[0], ref[1], box(1, 40, 40)], cfg, 1, conf)
    assert ok and info["tied"] == 1, info
