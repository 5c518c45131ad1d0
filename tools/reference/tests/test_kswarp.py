"""KSWarp (§5) in its three forms against values computed by hand on tiny maps, the code form's
grid_sample read against the spec's description, and the peak pick / top-K order."""

import math

import _path  # noqa: F401
import numpy as np
import torch
import torch.nn.functional as F

import config
import network


def _cfg(form, conv, classes=1):
    return config.parse(dict(classes=[f"c{i}" for i in range(classes)], kswarp=form,
                             box_convention=conv, point_range=[0, 0, -1, 8, 6, 1],
                             voxel_size=[0.5, 0.5, 2.0]))


def _heads(H=6, W=8, C=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"center": torch.rand(C, H, W, generator=g), "corner": torch.rand(C, H, W, generator=g),
            "xy": torch.zeros(2, H, W), "z": torch.zeros(1, H, W), "dim": torch.zeros(3, H, W),
            "dir": torch.zeros(2, H, W)}


def test_off_is_center():
    h = _heads()
    assert torch.equal(network.kswarp(h, _cfg("off", "paper"), 1), h["center"])


def test_paper_form_hand_computed():
    # R = 1, voxel 0.5 m: a box at pixel (row 2, col 3) with dx = 0.5, dy = 0.25,
    # l = 2 m (4 px), w = 1 m (2 px), heading 0: center (3.5, 2.25), corners at
    # x = 3.5 +- 2, y = 2.25 +- 1 -> (5.5, 3.25), (5.5, 1.25), (1.5, 3.25), (1.5, 1.25).
    h = _heads()
    h["xy"][0, 2, 3], h["xy"][1, 2, 3] = 0.5, 0.25
    h["dim"][:, 2, 3] = torch.tensor([2.0, 1.0, 1.5])
    h["dir"][:, 2, 3] = torch.tensor([0.8, 0.0])  # (cos, sin), not unit: only atan2 matters
    cen, cor = h["center"][0].numpy().astype(np.float64), h["corner"][0].numpy().astype(np.float64)

    def bil(m, x, y):
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        return ((1 - fy) * ((1 - fx) * m[y0, x0] + fx * m[y0, x0 + 1])
                + fy * ((1 - fx) * m[y0 + 1, x0] + fx * m[y0 + 1, x0 + 1]))

    want = (bil(cen, 3.5, 2.25) + bil(cor, 5.5, 3.25) + bil(cor, 5.5, 1.25)
            + bil(cor, 1.5, 3.25) + bil(cor, 1.5, 1.25)) / 5
    got = network.kswarp(h, _cfg("paper", "paper"), 1)[0, 2, 3].item()
    assert abs(got - want) < 1e-6, (got, want)


def test_paper_form_rotated_and_outside():
    # Heading 90 deg: l runs along +y. Pixel (0, 0), no offset, l = 4 m (8 px), w = 1 m (2 px):
    # corners (0 -+ 1, 0 +- 4) -> (-1, 4), (1, 4), (-1, -4), (1, -4); only (1, 4) is inside;
    # (-1, 4) reads nothing (its neighbours x = -1, 0 have weight 1 and 0).
    h = _heads()
    h["dim"][:, 0, 0] = torch.tensor([4.0, 1.0, 1.0])
    h["dir"][:, 0, 0] = torch.tensor([0.0, 0.5])
    cen, cor = h["center"][0], h["corner"][0]
    want = (cen[0, 0] + cor[4, 1]) / 5
    got = network.kswarp(h, _cfg("paper", "paper"), 1)[0, 0, 0]
    assert abs(got - want) < 1e-6, (got, want)


def test_code_form_hand_computed():
    # Code convention: dims (w, l, h), dir (sin r, cos r); corners are the code's
    # LiDARInstance3DBoxes corners: local (xn*w, yn*l) rotated by x' = x cos r + y sin r,
    # y' = -x sin r + y cos r. r = 0, w = 1 m (2 px), l = 2 m (4 px), pixel (2, 3), dx = 0.5,
    # dy = 0.25: corners x = 3.5 -+ 1 -> 2.5, 4.5; y = 2.25 -+ 2 -> 0.25, 4.25; truncated to
    # x 2, 4 and y 0, 4. Confidence = center(2, 3) + mean of the 4 reads.
    h = _heads()
    h["xy"][0, 2, 3], h["xy"][1, 2, 3] = 0.5, 0.25
    h["dim"][:, 2, 3] = torch.tensor([1.0, 2.0, 1.5])
    h["dir"][:, 2, 3] = torch.tensor([0.0, 0.9])
    cen, cor = h["center"][0], h["corner"][0]
    want = cen[2, 3] + (cor[0, 2] + cor[4, 2] + cor[0, 4] + cor[4, 4]) / 4
    got = network.kswarp(h, _cfg("code", "code"), 1)[0, 2, 3]
    assert abs(got - want) < 1e-6, (got, want)


def test_code_form_last_row_col_read_zero_and_negative_truncates_toward_zero():
    # Pixel (5, 7) = last row and column, w = l = 1 m (2 px), r = 0: corners x 6.5, 8.5 ->
    # trunc 6, 8 -> clamp 6, 7; y 4.5, 6.5 -> 4, 5 (clamped). Column 7 and row 5 read 0, so only
    # (row 4, col 6) counts. Pixel (0, 0): corners -1..1 -> trunc(-1) = -1 -> 0 (clamp),
    # trunc(-0.5) = 0, trunc(1) = 1.
    h = _heads()
    h["dim"][:, 5, 7] = torch.tensor([1.0, 1.0, 1.0])
    h["dir"][:, 5, 7] = torch.tensor([0.0, 1.0])
    h["xy"][:, 5, 7] = 0.5
    h["dim"][:, 0, 0] = torch.tensor([1.0, 1.0, 1.0])
    h["dir"][:, 0, 0] = torch.tensor([0.0, 1.0])
    cen, cor = h["center"][0], h["corner"][0]
    conf = network.kswarp(h, _cfg("code", "code"), 1)
    assert abs(conf[0, 5, 7] - (cen[5, 7] + cor[4, 6] / 4)) < 1e-6
    # pixel (0,0): x in {-0.5, 0.5}... corners x = 0 -+ 1 = -1, 1; y = -1, 1 -> (0, 0), (0, 1),
    # (1, 0), (1, 1) after trunc + clamp.
    want00 = cen[0, 0] + (cor[0, 0] + cor[1, 0] + cor[0, 1] + cor[1, 1]) / 4
    assert abs(conf[0, 0, 0] - want00) < 1e-6


def test_code_nearest_equals_spec_description():
    # The code reads grid_sample(nearest, align_corners=False) at x/(W-1)*2-1: pixel
    # x + x/(W-1) - 0.5, rounded half to even. Interior x reads x; x = 0 (-0.5 -> -0) reads 0;
    # x = W-1 (W - 0.5) reads 0 (outside) when W is even -- the spec's "last row and column
    # read 0", true for every shipped map (400 x 352, 360 x 360) -- but reads W-1 when W is odd.
    g = torch.Generator().manual_seed(5)
    for H, W in ((14, 18), (13, 17), (400, 352)):
        img = torch.rand(H, W, generator=g)
        xs = torch.rand(4000, generator=g) * (W + 8) - 4
        ys = torch.rand(4000, generator=g) * (H + 8) - 4
        xs[:8] = torch.tensor([0.0, -0.7, W - 1.0, W - 0.5, W + 3.0, 1.0, W - 2.0, 0.3])
        got = network.code_nearest(img, xs, ys)
        xi = torch.clamp(torch.trunc(xs), 0, W - 1).long()
        yi = torch.clamp(torch.trunc(ys), 0, H - 1).long()
        zero = ((xi == W - 1) & (W % 2 == 0)) | ((yi == H - 1) & (H % 2 == 0))
        want = torch.where(zero, torch.zeros(()), img[yi, xi])
        assert torch.equal(got, want), (H, W)


def test_bilinear_equals_grid_sample_align_corners():
    g = torch.Generator().manual_seed(6)
    H, W = 9, 11
    img = torch.rand(H, W, generator=g)
    u = torch.rand(400, generator=g) * (H + 4) - 2
    v = torch.rand(400, generator=g) * (W + 4) - 2
    got = network.bilinear_sample(img, u, v)
    grid = torch.stack([v / (W - 1) * 2 - 1, u / (H - 1) * 2 - 1], -1).reshape(1, -1, 1, 2)
    want = F.grid_sample(img[None, None], grid, mode="bilinear", padding_mode="zeros",
                         align_corners=True).reshape(-1)
    assert (got - want).abs().max() < 1e-5


def test_peaks_order_and_threshold():
    conf = torch.zeros(2, 5, 5)
    conf[0, 1, 1] = 0.5
    conf[1, 1, 1] = 0.5      # same score, class 1 after class 0
    conf[0, 3, 3] = 0.5      # same score and class, later row
    conf[0, 3, 4] = 0.4      # not a peak (3x3 neighbour 0.5)
    conf[1, 4, 0] = 0.1      # not above the 0.1 threshold
    conf[1, 0, 4] = 0.7
    got = network.peaks(conf, 0.1, 3)
    assert [(c, r, q) for c, r, q, _ in got] == [(1, 0, 4), (0, 1, 1), (0, 3, 3)], got
    got = network.peaks(conf, 0.1, 50)
    assert [(c, r, q) for c, r, q, _ in got] == [(1, 0, 4), (0, 1, 1), (0, 3, 3), (1, 1, 1)], got


def test_decode_conventions():
    # One peak at (row 1, col 2), R = 1, voxel 0.5 m, range min (0, 0).
    h = _heads(C=1)
    h["center"].zero_()
    h["center"][0, 1, 2] = 0.9
    h["xy"][:, 1, 2] = torch.tensor([0.5, 0.25])
    h["z"][0, 1, 2] = -1.0
    h["dim"][:, 1, 2] = torch.tensor([1.6, 3.9, 1.5])
    h["dir"][:, 1, 2] = torch.tensor([0.6, 0.8])
    cfgc = _cfg("off", "code")
    (b,) = network.decode(h, h["center"], cfgc, 1)
    assert abs(b["x"] - 1.25) < 1e-6 and abs(b["y"] - 0.625) < 1e-6
    assert (b["w"], b["l"]) == (np.float32(1.6), np.float32(3.9))
    assert abs(b["z"] - (-1.0 + 0.75)) < 1e-6       # code: z of the bottom face + h/2
    r = math.atan2(0.6, 0.8)                          # code: (sin r, cos r), r = rotation_y
    assert abs(b["yaw"] - network.wrap_angle(-r - math.pi / 2)) < 1e-6
    cfgc.yaw_offset = True
    (b,) = network.decode(h, h["center"], cfgc, 1)
    assert abs(b["yaw"] - (-r)) < 1e-6
    (b,) = network.decode(h, h["center"], _cfg("off", "paper"), 1)
    assert (b["l"], b["w"]) == (np.float32(1.6), np.float32(3.9)) and abs(b["z"] + 1) < 1e-6
    assert abs(b["yaw"] - math.atan2(0.8, 0.6)) < 1e-6  # paper: (cos, sin)
