"""Losses of ../shared/spec/training.md §4, with the CenterNet focal loss for the heatmaps (the
code's earlier version; see docs/training.md for why it replaces the normalised MSE here)."""

import math

import torch

ALPHA, GAMMA, BETA = 0.5, 1.5, 1.0
_B = math.exp(GAMMA / ALPHA) - 1


def balanced_l1(pred, target):
    """Libra R-CNN's balanced L1, element-wise."""
    d = torch.abs(pred - target)
    small = ALPHA / _B * (_B * d + 1) * torch.log(_B * d / BETA + 1) - ALPHA * d
    large = GAMMA * d + GAMMA / _B - ALPHA * BETA
    return torch.where(d < BETA, small, large)


def focal_loss(pred, target, eps=1e-4):
    """CenterNet's penalty-reduced focal loss on probabilities pred [B, C, H, W] against a
    Gaussian heatmap target, normalised by the number of peaks (at least 1)."""
    p = pred.clamp(eps, 1 - eps)
    pos = target.eq(1).float()
    neg = 1 - pos
    pos_loss = torch.log(p) * (1 - p) ** 2 * pos
    neg_loss = torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * neg
    n = pos.sum().clamp(min=1.0)
    return -(pos_loss.sum() + neg_loss.sum()) / n


def gather(feat, index):
    """feat [B, C, H, W], index [B, K] (row * W + col) -> [B, K, C]."""
    B, C, H, W = feat.shape
    flat = feat.reshape(B, C, H * W)
    return torch.gather(flat, 2, index[:, None, :].expand(B, C, index.shape[1])).permute(0, 2, 1)


# (name, channels of the 8-vector target, weight)
REGRESSION_TERMS = [("xy", slice(0, 2), 1.0), ("z", slice(2, 3), 1.0), ("dim", slice(3, 6), 2.0),
                    ("dir", slice(6, 8), 0.5)]


def regression_outputs(heads):
    """The split head's regression maps as one [B, 8, H, W] in the target's order."""
    return torch.cat([heads["xy"], heads["z"], heads["dim"], heads["dir"]], dim=1)


def box_corners_3d(reg, pixel_size):
    """The 8 corners [..., 8, 3] in metres of boxes in the regression's units ([..., 8]: dx, dy
    in pixels, z, l, w, h in metres, cos and sin of the heading), relative to the centre pixel's
    corner. The heading pair is normalised first, so only its direction counts."""
    px, py = pixel_size
    centre = torch.stack([reg[..., 0] * px, reg[..., 1] * py, reg[..., 2]], dim=-1)
    norm = torch.sqrt(reg[..., 6] ** 2 + reg[..., 7] ** 2).clamp(min=1e-6)
    c, s = reg[..., 6] / norm, reg[..., 7] / norm
    signs = reg.new_tensor([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)])
    local = signs * reg[..., None, 3:6] / 2                               # [..., 8, 3]
    x = local[..., 0] * c[..., None] - local[..., 1] * s[..., None]
    y = local[..., 0] * s[..., None] + local[..., 1] * c[..., None]
    return centre[..., None, :] + torch.stack([x, y, local[..., 2]], dim=-1)


def box_corner_loss(pred, target, mask, pixel_size):
    """Mean L1 distance (metres, summed over x, y, z) between the 8 corners of the predicted and
    the target box at each object's centre pixel, normalised by the number of objects. The
    target's heading turned by pi gives the same box, so the closer of the two counts (as in
    Frustum PointNets' corner loss). Unlike the per-parameter terms it weighs each parameter by
    what it does to the box: a length error moves 8 corners, a heading error moves them by half
    the box's size; and L1 keeps pulling on errors of a few centimetres, which 3D IoU 0.7 needs."""
    got = box_corners_3d(pred, pixel_size)
    flipped = target.clone()
    flipped[..., 6:8] = -flipped[..., 6:8]
    d = torch.minimum((got - box_corners_3d(target, pixel_size)).abs().sum(-1).mean(-1),
                      (got - box_corners_3d(flipped, pixel_size)).abs().sum(-1).mean(-1))
    return (d * mask).sum() / mask.sum().clamp(min=1.0)


def total_loss(heads, targets, heatmap_weight=1.0, reg_weight=1.0, corner3d_weight=0.0,
               pixel_size=None):
    """Returns (sum, {term: value}) for one batch; reg_weight scales every regression term;
    corner3d_weight > 0 adds box_corner_loss (which needs the map's pixel_size in metres)."""
    terms = {"center": heatmap_weight * focal_loss(heads["center"], targets["center"]),
             "corner": heatmap_weight * focal_loss(heads["corner"], targets["corner"])}
    pred = gather(regression_outputs(heads), targets["index"])     # [B, K, 8]
    mask = targets["mask"][..., None]
    n = targets["mask"].sum() + 1e-4
    for name, sl, weight in REGRESSION_TERMS:
        e = balanced_l1(pred[..., sl], targets["reg"][..., sl]) * mask
        terms[name] = reg_weight * weight * e.sum() / n
    if corner3d_weight > 0:
        terms["corners3d"] = corner3d_weight * box_corner_loss(pred, targets["reg"], targets["mask"],
                                                               pixel_size)
    return sum(terms.values()), terms
