"""Sparse convs for training as gather-GEMM-scatter in plain PyTorch, so autograd differentiates
them (spconv's CPU backward needs CUDA: ../shared/spec/training.md §7). Rulebooks come from the
reference's numpy builder (tools/reference/network.py: sparse_rulebook), built per sample and
stacked into one batch."""

import numpy as np
import torch

import _path  # noqa: F401
import network as ref


def batch_rulebooks(coords_list, grid):
    """Rulebooks of the whole encoder (ref.SPARSE_LAYERS) for a batch.

    coords_list: per sample [N_b, 3] (z, y, x). Returns (taps: {rulebook key: LongTensor [M, K]
    into the previous stage's rows, -1 = no input}, out: [M_last, 4] (b, z, y, x) of the last
    stage, final grid (D, H, W)). Rows of each stage are the samples' rows in batch order.
    """
    taps = {}
    per_sample = [np.asarray(c, np.int64) for c in coords_list]
    shape = tuple(grid)
    for _prefix, op, k, s, p, key in ref.SPARSE_LAYERS:
        if key in taps:
            continue
        outs, tap_rows, base = [], [], 0
        new_shape = shape
        for c in per_sample:
            o, new_shape, t = ref.sparse_rulebook(c, shape, k, s, p, op == "subm")
            tap_rows.append(np.where(t >= 0, t + base, -1))
            base += c.shape[0]
            outs.append(o)
        taps[key] = torch.from_numpy(np.concatenate(tap_rows))
        per_sample = outs
        shape = new_shape
    last = np.concatenate([np.concatenate([np.full((o.shape[0], 1), b), o], axis=1)
                           for b, o in enumerate(per_sample)])
    return taps, torch.from_numpy(last), shape


def encoder_output_shape(grid):
    """(D, H, W) of the encoder's last stage for a voxel grid: the rulebook builder's own output
    shapes on an empty cloud, so no second formula for strided shapes exists."""
    shape = tuple(grid)
    for _prefix, op, k, s, p, _key in ref.SPARSE_LAYERS:
        if op != "subm":
            _, shape, _ = ref.sparse_rulebook(np.zeros((0, 3), np.int64), shape, k, s, p, False)
    return shape


def sparse_conv(feats, taps, weight):
    """feats [N, Cin], taps [M, K] (-1 = none), weight [kD, kH, kW, Cin, Cout] -> [M, Cout]."""
    n, cin = feats.shape
    k = taps.shape[1]
    padded = torch.cat([feats, feats.new_zeros(1, cin)])
    # index_select, not advanced indexing: its backward is index_add_, several times faster on
    # the CPU than the accumulating index_put_ of the latter.
    rows = torch.where(taps >= 0, taps, torch.full_like(taps, n)).reshape(-1)
    cols = padded.index_select(0, rows)                                       # [M * K, Cin]
    return cols.reshape(-1, k * cin) @ weight.reshape(k * cin, -1)


def to_bev_batch(feats, coords, batch, shape):
    """Last-stage features [M, C] at coords [M, 4] (b, z, y, x) -> [B, C * D, H, W], BEV
    channel c * D + d (spec §2), empty cells exactly 0."""
    D, H, W = shape
    C = feats.shape[1]
    dense = feats.new_zeros(batch, D, H, W, C)
    dense = dense.index_put((coords[:, 0], coords[:, 1], coords[:, 2], coords[:, 3]), feats)
    return dense.permute(0, 4, 1, 2, 3).reshape(batch, C * D, H, W)
