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


def total_loss(heads, targets, heatmap_weight=1.0, reg_weight=1.0):
    """Returns (sum, {term: value}) for one batch; reg_weight scales every regression term."""
    terms = {"center": heatmap_weight * focal_loss(heads["center"], targets["center"]),
             "corner": heatmap_weight * focal_loss(heads["corner"], targets["corner"])}
    pred = gather(regression_outputs(heads), targets["index"])     # [B, K, 8]
    mask = targets["mask"][..., None]
    n = targets["mask"].sum() + 1e-4
    for name, sl, weight in REGRESSION_TERMS:
        e = balanced_l1(pred[..., sl], targets["reg"][..., sl]) * mask
        terms[name] = reg_weight * weight * e.sum() / n
    return sum(terms.values()), terms
