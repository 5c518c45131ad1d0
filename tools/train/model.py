"""The CenterNet3D topology as a trainable torch.nn.Module whose state_dict has the checkpoint
names and layouts of the authors' code (spec §6: middle_encoder.*, backbone.*, bbox_head.*;
sparse weights [kD, kH, kW, Cin, Cout]), so tools/convert_checkpoint.py turns a checkpoint of it
into a model file.

The dense stages and their order are not written here a second time: forward() runs the
reference's Network.backbone and Network.heads (tools/reference/network.py) over this module's
parameters, with BatchNorm in training mode while training. Only the sparse encoder is our own
(gather-GEMM-scatter, sparse_ops.py), because the reference's runs through spconv, which has no
CPU backward.
"""

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import _path  # noqa: F401
import network as ref
import sparse_ops

BN_MOMENTUM = 0.01   # mmdet3d's default (spec training.md §5)
HEATMAP_PRIOR_BIAS = -2.19   # CenterNet's focal-loss prior (p = 0.1); see docs/training.md
# Bias init of the raw regression outputs: z of a KITTI car's center in the LiDAR frame and its
# (l, w, h) in metres (paper form).
INITIAL_REGRESSION = {"z_pred": [-0.9], "dim_pred": [3.9, 1.6, 1.56]}


class SparseConvWeight(nn.Module):
    def __init__(self, cin, cout, kernel):
        super().__init__()
        k = tuple(np.broadcast_to(np.asarray(kernel), 3).tolist())
        fan_in = cin * int(np.prod(k))
        self.weight = nn.Parameter(torch.randn(*k, cin, cout) * math.sqrt(2.0 / fan_in))


def _bn1d(c, eps):
    return nn.BatchNorm1d(c, eps=eps, momentum=BN_MOMENTUM)


def _bn2d(c, eps):
    return nn.BatchNorm2d(c, eps=eps, momentum=BN_MOMENTUM)


class _Container(nn.Module):
    """A named node of the checkpoint's module tree."""


def _conv_bn_stack(layers, eps, slope, bn):
    """nn.Sequential of (conv, BN, LeakyReLU) triples: conv at .0, .3, ..., BN at .1, .4, ..."""
    mods = []
    for conv, c in layers:
        mods += [conv, bn(c, eps), nn.LeakyReLU(slope)]
    return nn.Sequential(*mods)


class CenterNet3D(nn.Module):
    def __init__(self, cfg, point_features=4, encoder=(16, 32, 64, 64), backbone=64, head=64):
        super().__init__()
        self.cfg = cfg
        eps, slope = cfg.batch_norm_eps, cfg.leaky_relu_slope
        e0, e1, e2, e3 = encoder
        me = _Container()
        widths = {"conv0": [(point_features, e0), (e0, e0)], "down0": [(e0, e1)],
                  "conv1": [(e1, e1)] * 2, "down1": [(e1, e2)], "conv2": [(e2, e2)] * 3,
                  "down2": [(e2, e3)], "conv3": [(e3, e3)] * 3, "down3": [(e3, e3)]}
        for name, pairs in widths.items():
            kernel = (3, 1, 1) if name == "down3" else 3
            me.add_module(name, _conv_bn_stack([(SparseConvWeight(a, b, kernel), b) for a, b in pairs],
                                               eps, slope, _bn1d))
        self.middle_encoder = me
        bev = e3 * sparse_ops.encoder_output_shape(cfg.grid)[0]   # BEV channel = c * D + d
        bb = _Container()
        blocks = _conv_bn_stack([(nn.Conv2d(bev if i == 0 else backbone, backbone, 3, padding=1,
                                            bias=False), backbone) for i in range(4)], eps, slope, _bn2d)
        bb.blocks = nn.ModuleList([blocks])
        dcn_block = _Container()
        dcn_block.conv = _Container()
        dcn_block.conv.offset_mask_conv = nn.Conv2d(backbone, 27, 3, padding=1, bias=True)
        nn.init.zeros_(dcn_block.conv.offset_mask_conv.weight)
        nn.init.zeros_(dcn_block.conv.offset_mask_conv.bias)
        dcn = _Container()
        dcn.weight = nn.Parameter(torch.randn(backbone, backbone, 3, 3) * math.sqrt(2.0 / (9 * backbone)))
        dcn.bias = nn.Parameter(torch.zeros(backbone))
        dcn_block.conv.dcnv2 = dcn
        dcn_block.actf = nn.Sequential(_bn2d(backbone, eps), nn.LeakyReLU(slope))
        deblock = nn.Sequential(dcn_block, nn.ConvTranspose2d(backbone, backbone, 2, stride=2, bias=False),
                                _bn2d(backbone, eps), nn.LeakyReLU(slope))
        bb.deblocks = nn.ModuleList([deblock])
        self.backbone = bb
        C = len(cfg.classes)
        outs = {"center_pred": C, "corner_pred": C, "xy_pred": 2, "z_pred": 1, "dim_pred": 3, "dir_pred": 2}
        hd = _Container()
        for name, cout in outs.items():
            m = nn.Sequential(nn.Conv2d(backbone, head, 3, padding=1, bias=True), nn.LeakyReLU(slope),
                              nn.Conv2d(head, cout, 1, bias=True))
            if name in ("center_pred", "corner_pred"):
                nn.init.constant_(m[2].bias, HEATMAP_PRIOR_BIAS)
            elif name in INITIAL_REGRESSION:
                # Start the raw regressions at a typical object instead of 0 m: the size loss
                # then begins near its minimum rather than 4 m away (faster start on 2 cores).
                with torch.no_grad():
                    m[2].bias.copy_(torch.tensor(INITIAL_REGRESSION[name]))
            hd.add_module(name, m)
        self.bbox_head = hd
        self._view = _ReferenceView(self, cfg)

    def forward(self, feats, taps, last_coords, batch, bev_shape):
        """Voxel features [N, F] of the whole batch and its rulebooks (sparse_ops.batch_rulebooks)
        -> the heads as the reference returns them, batched: {name: [B, c, H, W]}."""
        x = feats
        for prefix, _op, _k, _s, _p, key in ref.SPARSE_LAYERS:
            mod, idx = prefix.rsplit(".", 1)
            seq = getattr(self.middle_encoder, mod.split(".")[1])
            i = int(idx)
            x = sparse_ops.sparse_conv(x, taps[key], seq[i].weight)
            x = F.leaky_relu(seq[i + 1](x), self.cfg.leaky_relu_slope)
        bev = sparse_ops.to_bev_batch(x, last_coords, batch, bev_shape)
        return self._view.heads(self._view.backbone(bev))


class _ReferenceView(ref.Network):
    """The reference's dense stages over a CenterNet3D module: `w` maps checkpoint names to this
    module's parameters and `bn_act` runs its BatchNorm modules (training or eval mode as the
    module is). Network.__init__ is not called: it builds the spconv encoder, not needed here."""

    def __init__(self, model, cfg):  # noqa: super().__init__ deliberately skipped
        self.cfg = cfg
        self.head_specs = ref.SPLIT_HEADS
        self._model = [model]   # a list, so the module is not registered as a child twice

    @property
    def w(self):
        return dict(self._model[0].named_parameters())

    def bn_act(self, x, prefix):
        bn = self._model[0].get_submodule(prefix)
        return F.leaky_relu(bn(x), self.cfg.leaky_relu_slope)

    @staticmethod
    def dcnv2(x, om, weight, bias):
        return dcnv2_grid_sample(x, om, weight, bias)


def dcnv2_grid_sample(x, om, weight, bias):
    """DCNv2 with the semantics of the reference's dcnv2 (spec §3: tap t = i * 3 + j samples
    (h - 1 + i + dy, w - 1 + j + dx) bilinearly, neighbours outside the map 0, times the
    sigmoid mask), as 9 grid_samples and one matmul: torchvision's CPU backward of
    deform_conv2d took 1.6 s of a 10 s iteration here, this one a fraction of it.
    tests/test_train.py checks it against the reference."""
    B, C, H, W = x.shape
    rows = torch.arange(H, dtype=x.dtype)[:, None].expand(H, W)
    cols = torch.arange(W, dtype=x.dtype)[None, :].expand(H, W)
    mask = torch.sigmoid(om[:, 18:27])
    samples = []
    for t in range(9):
        i, j = divmod(t, 3)
        h = rows - 1 + i + om[:, 2 * t]
        w = cols - 1 + j + om[:, 2 * t + 1]
        # align_corners=True: grid -1 / +1 are pixel centres 0 / W-1; zeros padding gives the
        # out-of-map neighbours 0, and a sample past -1 or W reads 0 altogether.
        grid = torch.stack([w / max(W - 1, 1) * 2 - 1, h / max(H - 1, 1) * 2 - 1], dim=-1)
        s = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        samples.append(s * mask[:, t:t + 1])
    cols9 = torch.stack(samples, dim=2)                         # [B, C, 9, H, W]
    out = torch.einsum("oct,bcthw->bohw", weight.reshape(weight.shape[0], C, 9), cols9)
    return out + bias[None, :, None, None]
