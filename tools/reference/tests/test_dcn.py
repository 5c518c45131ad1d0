"""DCNv2 through torchvision against torch conv2d (zero offsets, mask 1) and against a brute-force
numpy implementation of spec §3 (mmcv semantics) with random offsets and masks."""

import _path  # noqa: F401
import numpy as np
import torch
import torch.nn.functional as F

import network


def _brute_dcn(x, om, w, b):
    """Spec §3 literally: tap t = i*3+j, dy = ch[2t], dx = ch[2t+1], mask = sigmoid(ch[18+t]);
    sample at (h_out-1+i+dy, w_out-1+j+dx), 0 unless -1 < h < H and -1 < w < W, bilinear with
    outside neighbours 0."""
    C, H, W = x.shape
    Co = w.shape[0]
    out = np.zeros((Co, H, W), np.float64)

    def px(c, i, j):
        return x[c, i, j] if 0 <= i < H and 0 <= j < W else 0.0

    for ho in range(H):
        for wo in range(W):
            for i in range(3):
                for j in range(3):
                    t = i * 3 + j
                    dy, dx = om[2 * t, ho, wo], om[2 * t + 1, ho, wo]
                    m = 1 / (1 + np.exp(-om[18 + t, ho, wo]))
                    h = ho - 1 + i + dy
                    ww = wo - 1 + j + dx
                    if not (-1 < h < H and -1 < ww < W):
                        continue
                    h0, w0 = int(np.floor(h)), int(np.floor(ww))
                    lh, lw = h - h0, ww - w0
                    s = np.array([(1 - lh) * (1 - lw) * px(c, h0, w0) + (1 - lh) * lw * px(c, h0, w0 + 1)
                                  + lh * (1 - lw) * px(c, h0 + 1, w0) + lh * lw * px(c, h0 + 1, w0 + 1)
                                  for c in range(C)])
                    out[:, ho, wo] += w[:, :, i, j] @ (m * s)
    return out + b[:, None, None]


def test_zero_offset_unit_mask_is_conv2d():
    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.normal(size=(1, 5, 7, 9)).astype(np.float32))
    w = torch.from_numpy(rng.normal(size=(4, 5, 3, 3)).astype(np.float32))
    b = torch.from_numpy(rng.normal(size=4).astype(np.float32))
    om = torch.zeros(1, 27, 7, 9)
    om[:, 18:] = 1e4  # sigmoid -> exactly 1
    got = network.dcnv2(x, om, w, b)
    want = F.conv2d(x, w, b, padding=1)
    assert torch.allclose(got, want, atol=1e-5, rtol=1e-5), (got - want).abs().max()


def test_random_offsets_match_spec_brute_force():
    rng = np.random.default_rng(4)
    C, H, W, Co = 3, 5, 6, 2
    x = rng.normal(size=(C, H, W)).astype(np.float32)
    w = rng.normal(size=(Co, C, 3, 3)).astype(np.float32)
    b = rng.normal(size=Co).astype(np.float32)
    om = rng.normal(size=(27, H, W)).astype(np.float32)
    om[:18] *= 1.5  # offsets of a pixel or two: samples cross the border too
    om[0, 0, 0], om[1, 0, 0] = -0.25, 0.5   # a sample at h = -1.25: outside, counts 0
    got = network.dcnv2(torch.from_numpy(x)[None], torch.from_numpy(om)[None],
                        torch.from_numpy(w), torch.from_numpy(b))[0].numpy()
    want = _brute_dcn(x.astype(np.float64), om.astype(np.float64), w.astype(np.float64), b)
    assert np.abs(got - want).max() < 1e-4, np.abs(got - want).max()


def test_offset_channel_order_dy_then_dx():
    # Shift only tap t = 4 (the center) by dx = +1: output must read the right-hand neighbour.
    x = torch.arange(20, dtype=torch.float32).reshape(1, 1, 4, 5)
    w = torch.zeros(1, 1, 3, 3)
    w[0, 0, 1, 1] = 1
    om = torch.zeros(1, 27, 4, 5)
    om[:, 18:] = 1e4
    om[0, 2 * 4 + 1] = 1.0  # dx of tap 4
    got = network.dcnv2(x, om, w, None)[0, 0]
    want = torch.cat([x[0, 0, :, 1:], torch.zeros(4, 1)], dim=1)
    assert torch.equal(got, want), got
