"""spconv 2.x SubMConv3d / SparseConv3d with checkpoint-layout weights permuted by
network.sparse_weight_to_spconv2, against a brute-force numpy sparse conv written from spec §2
(cross-correlation: output o reads input o*s - p + k; SubM keeps the input sites)."""

import _path  # noqa: F401
import numpy as np
import torch

import spconv.pytorch as spconv

import network


def _brute(coords, feats, shape, w, k, s, p, subm):
    """coords [N,3] (z,y,x), w [kD,kH,kW,Cin,Cout] (spconv 1.x). Returns dict site -> feature."""
    k, s, p = (np.broadcast_to(np.asarray(v), 3) for v in (k, s, p))
    site = {tuple(c): f for c, f in zip(coords.tolist(), feats.astype(np.float64))}
    if subm:
        outs = set(site)
        p = (k - 1) // 2
        s = np.ones(3, int)
    else:
        oshape = (np.asarray(shape) + 2 * p - k) // s + 1
        outs = set()
        for c in site:
            for o in np.ndindex(*oshape):
                d = np.asarray(c) - (np.asarray(o) * s - p)
                if np.all(d >= 0) and np.all(d < k):
                    outs.add(o)
    res = {}
    for o in outs:
        acc = np.zeros(w.shape[4])
        for kk in np.ndindex(*k):
            src = tuple(int(v) for v in np.asarray(o) * s - p + np.asarray(kk))
            if src in site:
                acc += site[src] @ w[kk].astype(np.float64)
        res[tuple(int(v) for v in o)] = acc
    return res


def _check(shape, n, cin, cout, k, s, p, subm, seed):
    rng = np.random.default_rng(seed)
    D, H, W = shape
    flat = rng.choice(D * H * W, size=n, replace=False)
    coords = np.stack(np.unravel_index(flat, shape), axis=1).astype(np.int32)
    feats = rng.normal(size=(n, cin)).astype(np.float32)
    ks = (k, k, k) if isinstance(k, int) else k
    w = rng.normal(size=(*ks, cin, cout)).astype(np.float32)
    if subm:
        m = spconv.SubMConv3d(cin, cout, k, stride=s, padding=p, bias=False, indice_key="t")
    else:
        m = spconv.SparseConv3d(cin, cout, k, stride=s, padding=p, bias=False, indice_key="t")
    m.weight.data = torch.from_numpy(network.sparse_weight_to_spconv2(w))
    idx = np.concatenate([np.zeros((n, 1), np.int32), coords], axis=1)
    with torch.no_grad():
        y = m(spconv.SparseConvTensor(torch.from_numpy(feats), torch.from_numpy(idx), list(shape), 1))
    got = {tuple(c[1:]): f for c, f in zip(y.indices.numpy().tolist(), y.features.numpy())}
    want = _brute(coords, feats, shape, w, k, s, p, subm)
    assert set(got) == set(want), (len(got), len(want))
    err = max(np.abs(got[c] - want[c]).max() for c in want)
    assert err < 1e-4, err
    if not subm:
        assert list(y.spatial_shape) == [int(v) for v in
                                         (np.asarray(shape) + 2 * np.broadcast_to(p, 3)
                                          - np.broadcast_to(ks, 3)) // np.broadcast_to(s, 3) + 1]


def test_subm3d_matches_brute_force():
    _check((5, 6, 7), 40, 3, 4, 3, 1, 1, True, 1)


def test_sparseconv3d_stride2_matches_brute_force():
    _check((5, 6, 7), 30, 3, 4, 3, 2, 1, False, 2)


def test_sparseconv3d_kernel311_stride211_pad0_matches_brute_force():
    # Layer 14 of §2: kernel (3,1,1), stride (2,1,1), no padding: D 5 -> 2.
    _check((5, 4, 6), 35, 4, 3, (3, 1, 1), (2, 1, 1), 0, False, 3)


def test_asymmetric_kernel_offsets_are_not_flipped():
    # One input site, a weight nonzero only at tap (kd,kh,kw) = (0,1,2): SubM output at
    # o = in - (k - 1) = in + (1, 0, -1) gets it (cross-correlation, o reads o - 1 + k).
    w = np.zeros((3, 3, 3, 1, 1), np.float32)
    w[0, 1, 2, 0, 0] = 1
    coords = np.array([[2, 2, 2], [3, 2, 1]], np.int32)  # the second is in + (1, 0, -1)
    feats = np.array([[5.0], [0.0]], np.float32)
    m = spconv.SubMConv3d(1, 1, 3, padding=1, bias=False, indice_key="a")
    m.weight.data = torch.from_numpy(network.sparse_weight_to_spconv2(w))
    idx = np.concatenate([np.zeros((2, 1), np.int32), coords], axis=1)
    with torch.no_grad():
        y = m(spconv.SparseConvTensor(torch.from_numpy(feats), torch.from_numpy(idx), [5, 5, 5], 1))
    got = {tuple(c[1:]): float(f[0]) for c, f in zip(y.indices.numpy().tolist(), y.features.numpy())}
    assert got == {(2, 2, 2): 0.0, (3, 2, 1): 5.0}, got
