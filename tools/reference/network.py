"""The CenterNet3D network, stage by stage, on PyTorch (CPU) + spconv 2.x + torchvision.

Written from ../shared/spec/centernet3d.md (sections cited below) and the semantics of the
training code (mmdetection3d 0.8 + spconv 1.x), not from the C++ runtime. Every function takes
and returns plain numpy / torch tensors in the training code's layouts: sparse features
[N, C], coordinates [N, 4] = (batch, z, y, x), dense maps [C, H, W].
"""

import math
import time

import numpy as np
import torch
import torch.nn.functional as F
import torchvision.ops

# spconv is imported where the reference's sparse encoder is built (Network.__init__), so the
# training pipeline (tools/train/), which runs its own autograd sparse convs, can reuse the
# dense stages and the decoder without it.

SPARSE_THREADS = 1   # see Network.sparse_encoder
BN_EPS = 1e-3
LEAKY = 0.01

# §2: (checkpoint prefix, op, kernel, stride, padding, rulebook key). BatchNorm of P.i is P.(i+1).
SPARSE_LAYERS = [
    ("middle_encoder.conv0.0", "subm", 3, 1, 1, "subm0"),
    ("middle_encoder.conv0.3", "subm", 3, 1, 1, "subm0"),
    ("middle_encoder.down0.0", "spconv", 3, 2, 1, "down0"),
    ("middle_encoder.conv1.0", "subm", 3, 1, 1, "subm1"),
    ("middle_encoder.conv1.3", "subm", 3, 1, 1, "subm1"),
    ("middle_encoder.down1.0", "spconv", 3, 2, 1, "down1"),
    ("middle_encoder.conv2.0", "subm", 3, 1, 1, "subm2"),
    ("middle_encoder.conv2.3", "subm", 3, 1, 1, "subm2"),
    ("middle_encoder.conv2.6", "subm", 3, 1, 1, "subm2"),
    ("middle_encoder.down2.0", "spconv", 3, 2, 1, "down2"),
    ("middle_encoder.conv3.0", "subm", 3, 1, 1, "subm3"),
    ("middle_encoder.conv3.3", "subm", 3, 1, 1, "subm3"),
    ("middle_encoder.conv3.6", "subm", 3, 1, 1, "subm3"),
    ("middle_encoder.down3.0", "spconv", (3, 1, 1), (2, 1, 1), 0, "down3"),
]

# §3: dense convs of the 2D backbone before the DCN: (conv prefix, BN prefix).
BACKBONE_CONVS = [(f"backbone.blocks.0.{i}", f"backbone.blocks.0.{i + 1}") for i in (0, 3, 6, 9)]
DCN_OFFSET = "backbone.deblocks.0.0.conv.offset_mask_conv"
DCN = "backbone.deblocks.0.0.conv.dcnv2"
DCN_BN = "backbone.deblocks.0.0.actf.0"
DECONV = "backbone.deblocks.0.1"
DECONV_BN = "backbone.deblocks.0.2"

# §4: head modules per variant, in dump order: (module, dump name, activation; "offset" is the
# config's xy_offset, "reg" the merged regression's per-channel mix).
SPLIT_HEADS = [("center_pred", "center", "sigmoid"), ("corner_pred", "corner", "sigmoid"),
               ("xy_pred", "xy", "offset"), ("z_pred", "z", None), ("dim_pred", "dim", None),
               ("dir_pred", "dir", "tanh")]
MERGE_HEADS = [("center_pred", "center", "sigmoid"), ("corner_pred", "corner", "sigmoid"),
               ("reg_pred", "reg", "reg")]
OPTIONAL_HEADS = [("vel_pred", "vel", None)]  # nuScenes velocity (2 channels, raw)


def offset_activation(y, xy_offset):
    """dx, dy from their logits: sigmoid (xy_offset "unit", spec §4) or sigmoid - 0.5 ("centred")."""
    s = torch.sigmoid(y)
    return s - 0.5 if xy_offset == "centred" else s


def bn_prefix(prefix):
    """BatchNorm of the conv at P.i is P.(i+1)."""
    head, i = prefix.rsplit(".", 1)
    return f"{head}.{int(i) + 1}"


def sparse_weight_to_spconv2(w):
    """Checkpoint (spconv 1.x) [kD, kH, kW, Cin, Cout] -> spconv 2.x KRSC [Cout, kD, kH, kW, Cin]."""
    return np.ascontiguousarray(np.transpose(w, (4, 0, 1, 2, 3)))


# ---------------------------------------------------------------------------------------------
# §1 voxelization

def voxelize(points, cfg):
    """Hard voxelization exactly as §1, vectorized.

    Returns (voxels [N, P, F] float32 zero-padded, num_points [N] int32, coords [N, 3] int32 (z, y, x)),
    voxels numbered in order of their first point.
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    nfeat = pts.shape[1]
    pr = np.asarray(cfg.point_range, dtype=np.float32)
    vs = np.asarray(cfg.voxel_size, dtype=np.float32)
    D, H, W = cfg.grid
    # Range filter: strictly inside on every axis (float32 comparisons).
    keep = np.all((pts[:, :3] > pr[:3]) & (pts[:, :3] < pr[3:]), axis=1)
    # Index = floor((p - min) / size), float32 arithmetic; dropped if outside [0, grid).
    c = np.floor((pts[:, :3] - pr[:3]) / vs).astype(np.int64)  # (x, y, z)
    keep &= np.all((c >= 0) & (c < np.array([W, H, D])), axis=1)
    idx = np.nonzero(keep)[0]
    cx, cy, cz = c[idx, 0], c[idx, 1], c[idx, 2]
    key = (cz * H + cy) * W + cx
    uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")             # voxel number -> unique slot
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)                  # unique slot -> voxel number
    vox_of_point = rank[inverse]
    if order.size > cfg.max_voxels:
        # The point that needs voxel number max_voxels stops the reading: it and all after go.
        stop = first[order[cfg.max_voxels]]              # position within idx
        idx, vox_of_point = idx[:stop], vox_of_point[:stop]
        order = order[:cfg.max_voxels]
    n = order.size
    # Slot of each point inside its voxel = how many earlier points went to the same voxel.
    srt = np.argsort(vox_of_point, kind="stable")
    sv = vox_of_point[srt]
    starts = np.searchsorted(sv, np.arange(n))
    slot = np.empty_like(srt)
    slot[srt] = np.arange(srt.size) - starts[sv]
    take = slot < cfg.max_points_per_voxel
    voxels = np.zeros((n, cfg.max_points_per_voxel, nfeat), dtype=np.float32)
    voxels[vox_of_point[take], slot[take]] = pts[idx[take]]
    num_points = np.bincount(vox_of_point[take], minlength=n).astype(np.int32)
    u = uniq[order]
    coords = np.stack([u // (H * W), (u // W) % H, u % W], axis=1).astype(np.int32)
    return voxels, num_points, coords


def voxelize_loop(points, cfg):
    """The same, as the plain one-point-at-a-time loop of the training code (for tests)."""
    pts = np.asarray(points, dtype=np.float32)
    pr = np.asarray(cfg.point_range, dtype=np.float32)
    vs = np.asarray(cfg.voxel_size, dtype=np.float32)
    D, H, W = cfg.grid
    table, voxels, counts, coords = {}, [], [], []
    for p in pts:
        if not all(pr[j] < p[j] < pr[j + 3] for j in range(3)):
            continue
        c = [int(np.floor((p[j] - pr[j]) / vs[j])) for j in range(3)]
        if not (0 <= c[0] < W and 0 <= c[1] < H and 0 <= c[2] < D):
            continue
        k = (c[2], c[1], c[0])
        v = table.get(k)
        if v is None:
            if len(voxels) >= cfg.max_voxels:
                break
            v = table[k] = len(voxels)
            voxels.append(np.zeros((cfg.max_points_per_voxel, pts.shape[1]), np.float32))
            counts.append(0)
            coords.append(k)
        if counts[v] < cfg.max_points_per_voxel:
            voxels[v][counts[v]] = p
            counts[v] += 1
    n = len(voxels)
    return (np.array(voxels, np.float32).reshape(n, cfg.max_points_per_voxel, pts.shape[1]),
            np.array(counts, np.int32), np.array(coords, np.int32).reshape(n, 3))


def mean_vfe(voxels, num_points):
    """HardSimpleVFE: sum over the (zero-padded) points, divided by the count (float32)."""
    s = np.zeros(voxels.shape[::2], dtype=np.float32)
    for i in range(voxels.shape[1]):
        s += voxels[:, i, :]
    return s / num_points.astype(np.float32)[:, None]


# ---------------------------------------------------------------------------------------------

def _t(a):
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


def bn_act(x, tensors, prefix, eps=BN_EPS, slope=LEAKY):
    """BatchNorm (eval, eps 1e-3) over dim 1, then LeakyReLU 0.01."""
    y = F.batch_norm(x, _t(tensors[prefix + ".running_mean"]), _t(tensors[prefix + ".running_var"]),
                     _t(tensors[prefix + ".weight"]), _t(tensors[prefix + ".bias"]),
                     training=False, eps=eps)
    return F.leaky_relu(y, slope)


class Network:
    """Holds the weights; each method is one stage."""

    def __init__(self, tensors, cfg):
        import spconv.pytorch as spconv

        self._spconv = spconv
        self.t = tensors
        self.cfg = cfg
        self.sparse = []
        for prefix, op, k, s, p, key in SPARSE_LAYERS:
            w = tensors[prefix + ".weight"]
            cin, cout = w.shape[3], w.shape[4]
            if op == "subm":
                m = spconv.SubMConv3d(cin, cout, k, stride=s, padding=p, bias=False, indice_key=key)
            else:
                m = spconv.SparseConv3d(cin, cout, k, stride=s, padding=p, bias=False, indice_key=key)
            kshape = tuple(w.shape[:3])
            assert tuple(m.weight.shape) == (cout, *kshape, cin), (prefix, m.weight.shape, w.shape)
            m.weight.data = _t(sparse_weight_to_spconv2(w))
            m.eval()
            self.sparse.append((prefix, m))
        self.head_specs = MERGE_HEADS if cfg.head == "merge" else SPLIT_HEADS
        self.head_specs = self.head_specs + [h for h in OPTIONAL_HEADS
                                             if f"bbox_head.{h[0]}.0.weight" in tensors]
        self.w = {k: _t(v) for k, v in tensors.items() if v.dtype != np.int64}

    def bn_act(self, x, prefix):
        return bn_act(x, self.t, prefix, self.cfg.batch_norm_eps, self.cfg.leaky_relu_slope)

    @staticmethod
    def dcnv2(x, om, weight, bias):
        return dcnv2(x, om, weight, bias)

    # §2 -------------------------------------------------------------------------------------
    def sparse_encoder(self, features, coords):
        """features [N, F] float32, coords [N, 3] (z, y, x) -> BEV [C*D, H, W] (channel c*D + d)."""
        D, H, W = self.cfg.grid
        idx = np.concatenate([np.zeros((coords.shape[0], 1), np.int32), coords], axis=1)
        # spconv 2.3.8 on the CPU with Debian's torch 1.13 gives wrong sums (errors ~1e-2 on
        # O(1) features, different from call to call) in the first calls of a process when torch
        # runs 2 intra-op threads; with 1 thread every layer matches a numpy sparse conv to ~1e-7
        # (tests/test_network.py). So the encoder runs single-threaded.
        threads = torch.get_num_threads()
        torch.set_num_threads(SPARSE_THREADS)
        try:
            x = self._spconv.SparseConvTensor(_t(features), torch.from_numpy(idx), [D, H, W], 1)
            for prefix, m in self.sparse:
                x = m(x)
                x = x.replace_feature(self.bn_act(x.features, bn_prefix(prefix)))
            return to_bev(x)
        finally:
            torch.set_num_threads(threads)

    # §3 -------------------------------------------------------------------------------------
    def backbone(self, bev):
        """bev [C, H, W], or a batch [B, C, H, W] (training) -> the same rank."""
        w = self.w
        x = bev if bev.dim() == 4 else bev.unsqueeze(0)
        for conv, bn in BACKBONE_CONVS:
            x = self.bn_act(F.conv2d(x, w[conv + ".weight"], None, padding=1), bn)
        om = F.conv2d(x, w[DCN_OFFSET + ".weight"], w[DCN_OFFSET + ".bias"], padding=1)
        x = self.dcnv2(x, om, w[DCN + ".weight"], w[DCN + ".bias"])
        x = self.bn_act(x, DCN_BN)
        x = F.conv_transpose2d(x, w[DECONV + ".weight"], None, stride=2)
        x = self.bn_act(x, DECONV_BN)
        return x if bev.dim() == 4 else x[0]

    # §4 -------------------------------------------------------------------------------------
    def xy_offset(self, y):
        return offset_activation(y, self.cfg.xy_offset)

    def heads(self, feat):
        """feat [C, H, W] -> {name: [c, H, W]}; a batch [B, C, H, W] -> {name: [B, c, H, W]}."""
        w = self.w
        x = feat if feat.dim() == 4 else feat.unsqueeze(0)
        out = {}
        for mod, name, act in self.head_specs:
            p = "bbox_head." + mod
            y = F.leaky_relu(F.conv2d(x, w[p + ".0.weight"], w[p + ".0.bias"], padding=1),
                             self.cfg.leaky_relu_slope)
            y = F.conv2d(y, w[p + ".2.weight"], w[p + ".2.bias"])
            if act == "offset":
                y = self.xy_offset(y)
            elif act == "sigmoid":
                y = torch.sigmoid(y)
            elif act == "tanh":
                y = torch.tanh(y)
            elif act == "reg":   # dx, dy, z, l, w, h, cos, sin (+ vx, vy with velocity)
                y = torch.cat([self.xy_offset(y[:, 0:2]), y[:, 2:6], torch.tanh(y[:, 6:8]),
                               y[:, 8:]], dim=1)
            out[name] = (y if feat.dim() == 4 else y[0]).contiguous()
        return out


def to_bev(x):
    """Sparse tensor of the last stage -> dense [C*D, H, W], BEV channel = c*D + d, cells with no
    active site exactly 0."""
    dense = x.dense()                          # [1, C, D, H, W]
    _, c, d, h, w = dense.shape
    return dense.reshape(c * d, h, w).contiguous()


def dcnv2(x, om, weight, bias):
    """mmcv ModulatedDeformConv2d (§3): om channels 0..17 = offsets (dy, dx per tap t = i*3+j),
    18..26 = mask logits. torchvision's offset layout is the same (2t = dy, 2t+1 = dx)."""
    offset = om[:, :18]
    mask = torch.sigmoid(om[:, 18:27])
    return torchvision.ops.deform_conv2d(x, offset, weight, bias, stride=1, padding=1,
                                         dilation=1, mask=mask)


# ---------------------------------------------------------------------------------------------
# §5 decoding

def regression(heads, cfg):
    """Per-pixel box regression in the decoder's terms, each [H, W]:
    dx, dy, z (of the box as regressed), size channels s0..s2 (paper l,w,h / code w,l,h),
    direction pair (paper cos,sin / code sin,cos)."""
    if "reg" in heads:
        r = heads["reg"]
        xy, z, dim, d = r[0:2], r[2], r[3:6], r[6:8]
    else:
        xy, z, dim, d = heads["xy"], heads["z"][0], heads["dim"], heads["dir"]
    return xy[0], xy[1], z, dim, d


def bilinear_sample(img, u, v):
    """Spec kernel b = max(0,1-|i-u|)·max(0,1-|j-v|) over the 4 integer neighbours, outside = 0.
    img [H, W]; u (row), v (col) float arrays of any equal shape."""
    H, W = img.shape
    i0 = torch.floor(u)
    j0 = torch.floor(v)
    out = torch.zeros_like(u)
    for di in (0, 1):
        for dj in (0, 1):
            i = i0 + di
            j = j0 + dj
            wgt = torch.clamp(1 - torch.abs(i - u), min=0) * torch.clamp(1 - torch.abs(j - v), min=0)
            inside = (i >= 0) & (i < H) & (j >= 0) & (j < W)
            ii = torch.where(inside, i, torch.zeros_like(i)).long()
            jj = torch.where(inside, j, torch.zeros_like(j)).long()
            out = out + torch.where(inside, wgt * img[ii, jj], torch.zeros_like(u))
    return out


def box_pixels(heads, cfg, R):
    """Per pixel: center (cx, cy) in pixels and the four BEV corners [4, H, W] each (x, y)."""
    dx, dy, _, dim, d = regression(heads, cfg)
    H, W = dx.shape
    rows = torch.arange(H, dtype=torch.float32)[:, None].expand(H, W)
    cols = torch.arange(W, dtype=torch.float32)[None, :].expand(H, W)
    cx = cols + dx
    cy = rows + dy
    sx = np.float32(R * cfg.voxel_size[0])
    sy = np.float32(R * cfg.voxel_size[1])
    if cfg.box_convention == "paper":
        # l along the heading theta = atan2(sin, cos), w across it.
        th = torch.atan2(d[1], d[0])
        c, s = torch.cos(th), torch.sin(th)
        hl = dim[0] / sx / 2
        hw = dim[1] / sy / 2
        xs = [cx + a * hl * c - b * hw * s for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
        ys = [cy + a * hl * s + b * hw * c for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    else:
        # The code's LiDARInstance3DBoxes(x, y, z, w, l, h, r).corners in pixel units: local
        # (xn*w, yn*l), xn, yn in {-1/2, +1/2}, rotated by rotation_3d_in_axis(axis=2):
        # x' = x cos r + y sin r, y' = -x sin r + y cos r.
        r = torch.atan2(d[0], d[1])
        c, s = torch.cos(r), torch.sin(r)
        ew = dim[0] / sx
        el = dim[1] / sy
        xs, ys = [], []
        for xn, yn in ((-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5), (0.5, 0.5)):
            px, py = xn * ew, yn * el
            xs.append(cx + (px * c + py * s))
            ys.append(cy + (-px * s + py * c))
    return cx, cy, torch.stack(xs), torch.stack(ys)


def code_nearest(img, xs, ys):
    """The code form's corner read: truncate toward zero, clamp into the map, then
    grid_sample(mode='nearest', align_corners=False) of x/(W-1)*2-1 (as the training code)."""
    H, W = img.shape
    xi = torch.clamp(torch.trunc(xs), 0, W - 1)
    yi = torch.clamp(torch.trunc(ys), 0, H - 1)
    gx = xi / (W - 1) * 2 - 1
    gy = yi / (H - 1) * 2 - 1
    grid = torch.stack([gx, gy], dim=-1).reshape(1, -1, 1, 2)
    out = F.grid_sample(img[None, None], grid, mode="nearest", padding_mode="zeros",
                        align_corners=False)
    return out.reshape(xs.shape)


def kswarp(heads, cfg, R):
    """Confidence map [C, H, W] (§5) in the config's form."""
    center, corner = heads["center"], heads["corner"]
    if cfg.kswarp == "off":
        return center.clone()
    cx, cy, xs, ys = box_pixels(heads, cfg, R)
    out = torch.empty_like(center)
    for k in range(center.shape[0]):
        if cfg.kswarp == "paper":
            acc = bilinear_sample(center[k], cy, cx)
            for q in range(4):
                acc = acc + bilinear_sample(corner[k], ys[q], xs[q])
            out[k] = acc / 5
        else:
            reads = code_nearest(corner[k], xs, ys)      # [4, H, W]
            out[k] = (reads + center[k][None]).mean(dim=0)
    return out


def peaks(conf, threshold, top_k):
    """3x3 max-pool peaks above the threshold; top-K by (score desc, class, row, col asc).
    Returns a list of (class, row, col, score)."""
    pooled = F.max_pool2d(conf[None], 3, stride=1, padding=1)[0]
    keep = (conf == pooled) & (conf > threshold)
    c, r, q = torch.nonzero(keep, as_tuple=True)
    s = conf[c, r, q]
    rows = sorted(zip((-s).tolist(), c.tolist(), r.tolist(), q.tolist()))[:top_k]
    return [(cl, row, col, -ns) for ns, cl, row, col in rows]


def wrap_angle(a):
    """To [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def decode(heads, conf, cfg, R):
    """Boxes in the runtime convention (§5): LiDAR frame, geometric center, l along the heading,
    heading theta counter-clockwise from +x, wrapped to [-pi, pi)."""
    dx, dy, z, dim, d = regression(heads, cfg)
    sx = np.float32(R * cfg.voxel_size[0])
    sy = np.float32(R * cfg.voxel_size[1])
    x0, y0 = np.float32(cfg.point_range[0]), np.float32(cfg.point_range[1])
    boxes = []
    for cl, row, col, score in peaks(conf, cfg.score_threshold, cfg.top_k):
        bx = float((np.float32(col) + np.float32(dx[row, col])) * sx + x0)
        by = float((np.float32(row) + np.float32(dy[row, col])) * sy + y0)
        s0, s1, s2 = (float(dim[i, row, col]) for i in range(3))
        zz = float(z[row, col])
        if cfg.box_convention == "paper":
            l, w, h = s0, s1, s2
            theta = math.atan2(float(d[1, row, col]), float(d[0, row, col]))
        else:
            w, l, h = s0, s1, s2
            zz = zz + h / 2
            r = math.atan2(float(d[0, row, col]), float(d[1, row, col]))
            theta = -r if cfg.yaw_offset else -r - math.pi / 2
        box = {"class": cfg.classes[cl], "score": float(score), "x": bx, "y": by, "z": zz,
               "l": l, "w": w, "h": h, "yaw": wrap_angle(theta),
               "cell": {"class": cl, "row": row, "col": col}}
        vel = heads["vel"] if "vel" in heads else heads["reg"][8:10] if "reg" in heads else None
        if vel is not None and vel.shape[0] == 2:
            box["vx"] = float(vel[0, row, col])
            box["vy"] = float(vel[1, row, col])
        boxes.append(box)
    return boxes


# ---------------------------------------------------------------------------------------------

STAGES = ["voxelize", "sparse_encoder", "backbone", "heads", "decode"]


def run(points, tensors, cfg, net=None):
    """Whole network on one frame. Returns (boxes, dump: dict name -> float32 numpy, timing_ms):
    timing_ms has each stage's wall time and, as <stage>_cpu, the process CPU time of it (all
    threads), plus total / total_cpu."""
    net = net or Network(tensors, cfg)
    wall, cpu = [time.perf_counter()], [time.process_time()]

    def mark():
        wall.append(time.perf_counter())
        cpu.append(time.process_time())

    with torch.no_grad():
        voxels, num_points, coords = voxelize(points, cfg)
        feats = mean_vfe(voxels, num_points)
        mark()
        bev = net.sparse_encoder(feats, coords)
        mark()
        feat = net.backbone(bev)
        mark()
        heads = net.heads(feat)
        mark()
        D, H, W = cfg.grid
        R = W // feat.shape[2]
        conf = kswarp(heads, cfg, R)
        boxes = decode(heads, conf, cfg, R)
        mark()
    tm = {}
    for i, name in enumerate(STAGES):
        tm[name] = (wall[i + 1] - wall[i]) * 1e3
        tm[name + "_cpu"] = (cpu[i + 1] - cpu[i]) * 1e3
    tm["total"] = (wall[-1] - wall[0]) * 1e3
    tm["total_cpu"] = (cpu[-1] - cpu[0]) * 1e3
    coords4 = np.concatenate([np.zeros((coords.shape[0], 1), np.int32), coords], axis=1)
    dump = {"voxel_features": feats, "voxel_coords": coords4.astype(np.float32),
            "bev": bev.numpy(), "backbone": feat.numpy()}
    for name, y in heads.items():
        dump[name] = y.numpy()
    dump["confidence"] = conf.numpy()
    dump = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in dump.items()}
    return boxes, dump, tm


# ---------------------------------------------------------------------------------------------
# A plain numpy sparse conv (spec §2), independent of spconv, for cross-checks.

def sparse_rulebook(coords, shape, k, s, p, subm):
    """Rulebook of one sparse conv (spec §2) on coords [N, 3] (z, y, x) in a grid of `shape`.

    Returns (out_coords [M, 3] int64, out_shape, taps [M, K] int64): taps[m, t] is the input row
    that kernel offset t (flattened kd, kh, kw, x fastest) of output site m reads, or -1.
    SubM: output sites = input sites (in input order), stride 1, padding (k - 1) / 2; SpConv: the
    sites some active input reaches, sorted by flat index.
    """
    k, s, p = (np.broadcast_to(np.asarray(v, dtype=np.int64), 3) for v in (k, s, p))
    shape = np.asarray(shape, dtype=np.int64)
    coords = np.asarray(coords, dtype=np.int64).reshape(-1, 3)
    if subm:
        s, p = np.ones(3, np.int64), (k - 1) // 2
        oshape = shape
        out = coords
    else:
        oshape = (shape + 2 * p - k) // s + 1
        cand = []
        for kk in np.ndindex(*k):
            o = coords + p - np.asarray(kk)
            ok = np.all((o % s == 0) & (o >= 0) & (o // s < oshape), axis=1)
            cand.append(o[ok] // s)
        flat = np.unique(np.ravel_multi_index(np.concatenate(cand).T, oshape))
        out = np.stack(np.unravel_index(flat, oshape), axis=1).reshape(-1, 3)
    key_in = np.ravel_multi_index(coords.T, shape)
    order = np.argsort(key_in)
    sorted_keys = key_in[order]
    taps = np.full((out.shape[0], int(np.prod(k))), -1, np.int64)
    for t, kk in enumerate(np.ndindex(*k)):
        src = out * s - p + np.asarray(kk)
        ok = np.all((src >= 0) & (src < shape), axis=1)
        if sorted_keys.size == 0 or not ok.any():
            continue
        key = np.ravel_multi_index(src[ok].T, shape)
        pos = np.minimum(np.searchsorted(sorted_keys, key), sorted_keys.size - 1)
        hit = sorted_keys[pos] == key
        taps[np.nonzero(ok)[0][hit], t] = order[pos[hit]]
    return out, tuple(int(v) for v in oshape), taps


def sparse_conv_numpy(coords, feats, shape, w, k, s, p, subm):
    """coords [N, 3] (z, y, x) int, feats [N, Cin], w [kD, kH, kW, Cin, Cout] (checkpoint layout).
    Returns (out_coords [M, 3] sorted by flat index, out_feats [M, Cout] float64)."""
    out, _, taps = sparse_rulebook(coords, shape, k, s, p, subm)
    acc = np.zeros((out.shape[0], w.shape[4]), np.float64)
    f64 = np.asarray(feats).astype(np.float64)
    for t, kk in enumerate(np.ndindex(*w.shape[:3])):
        rows = np.nonzero(taps[:, t] >= 0)[0]
        acc[rows] += f64[taps[rows, t]] @ w[kk].astype(np.float64)
    return out, acc


def sparse_encoder_numpy(coords, feats, tensors, cfg):
    """The whole §2 encoder with sparse_conv_numpy in float64, to dense BEV [C*D, H, W]."""
    shape = cfg.grid
    c, f = np.asarray(coords), np.asarray(feats, np.float64)
    for prefix, op, k, s, p, _key in SPARSE_LAYERS:
        c, f = sparse_conv_numpy(c, f, shape, tensors[prefix + ".weight"], k, s, p, op == "subm")
        if op != "subm":
            k3, s3, p3 = (np.broadcast_to(np.asarray(v), 3) for v in (k, s, p))
            shape = tuple(int(v) for v in (np.asarray(shape) + 2 * p3 - k3) // s3 + 1)
        bn = bn_prefix(prefix)
        g = ((f - tensors[bn + ".running_mean"]) / np.sqrt(tensors[bn + ".running_var"].astype(np.float64)
                                                           + cfg.batch_norm_eps)
             * tensors[bn + ".weight"] + tensors[bn + ".bias"])
        f = np.where(g > 0, g, cfg.leaky_relu_slope * g)
    dense = np.zeros((f.shape[1], *shape))
    dense[:, c[:, 0], c[:, 1], c[:, 2]] = f.T
    return dense.reshape(f.shape[1] * shape[0], shape[1], shape[2])
