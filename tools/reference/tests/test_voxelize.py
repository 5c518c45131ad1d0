"""Voxelization (§1) on a hand-made cloud with the answer written out, and the vectorized
version against the plain point-by-point loop on random clouds, the voxel cap included."""

import _path  # noqa: F401
import numpy as np

import config
import network


def _cfg(**kw):
    base = dict(classes=["Car"], point_range=[0, 0, 0, 4, 2, 1], voxel_size=[1, 1, 1],
                max_points_per_voxel=2, max_voxels=3)
    base.update(kw)
    return config.parse(base)


def test_hand_made_cloud():
    cfg = _cfg()
    assert cfg.grid == (1, 2, 4)
    pts = np.array([
        [0.5, 0.5, 0.5, 1],   # voxel 0 at (z,y,x) = (0,0,0)
        [0.0, 0.5, 0.5, 2],   # x == min: not strictly inside, dropped
        [3.5, 1.5, 0.5, 3],   # voxel 1 at (0,1,3)
        [0.7, 0.2, 0.1, 4],   # voxel 0, second point
        [0.9, 0.9, 0.9, 5],   # voxel 0 full (2 points): skipped, reading goes on
        [4.0, 1.0, 0.5, 6],   # x == max: dropped
        [1.5, 0.5, -0.1, 7],  # z below range: dropped
        [2.5, 0.5, 0.5, 8],   # voxel 2 at (0,0,2)
        [3.5, 1.2, 0.2, 9],   # voxel 1, second point
        [1.5, 1.5, 0.5, 10],  # would be voxel 3 > cap 3: reading stops here
        [0.5, 0.5, 0.5, 11],  # after the stop: dropped although voxel 0 ... is full anyway
        [2.5, 0.6, 0.6, 12],  # after the stop: dropped although voxel 2 has room
    ], np.float32)
    vox, num, coords = network.voxelize(pts, cfg)
    assert coords.tolist() == [[0, 0, 0], [0, 1, 3], [0, 0, 2]]
    assert num.tolist() == [2, 2, 1]
    assert vox[0, :, 3].tolist() == [1, 4]
    assert vox[1, :, 3].tolist() == [3, 9]
    assert vox[2, :, 3].tolist() == [8, 0]
    feats = network.mean_vfe(vox, num)
    np.testing.assert_allclose(feats[0], [0.6, 0.35, 0.3, 2.5], rtol=1e-6)
    np.testing.assert_allclose(feats[2], [2.5, 0.5, 0.5, 8], rtol=1e-6)
    for a, b in zip(network.voxelize_loop(pts, cfg), (vox, num, coords)):
        assert np.array_equal(a, b)


def test_float32_floor():
    # 0.3 / 0.1 in float32 is 3.0000002 -> index 3 (float64 would give 2.9999999999999996 -> 2).
    cfg = _cfg(point_range=[0, 0, 0, 1, 1, 1], voxel_size=[0.1, 1, 1], max_voxels=10)
    pts = np.array([[0.3, 0.5, 0.5, 0]], np.float32)
    assert float(np.float32(0.3) / np.float32(0.1)) >= 3.0
    _, _, coords = network.voxelize(pts, cfg)
    assert coords.tolist() == [[0, 0, int(np.floor(np.float32(0.3) / np.float32(0.1)))]]


def test_vectorized_equals_loop_random():
    rng = np.random.default_rng(7)
    for cap in (10**6, 50):
        cfg = _cfg(point_range=[0, -2, -1, 4, 2, 1], voxel_size=[0.25, 0.25, 0.5],
                   max_points_per_voxel=3, max_voxels=cap)
        pts = np.concatenate([rng.uniform([-0.5, -2.5, -1.5, 0], [4.5, 2.5, 1.5, 1], (3000, 4)),
                              rng.uniform([1, -0.5, 0, 0], [1.5, 0, 0.5, 1], (500, 4))]
                             ).astype(np.float32)
        got = network.voxelize(pts, cfg)
        want = network.voxelize_loop(pts, cfg)
        assert got[0].shape[0] == min(cap, want[0].shape[0])
        for a, b in zip(got, want):
            assert np.array_equal(a, b)
