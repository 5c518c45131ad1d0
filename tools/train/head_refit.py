"""Refits the last layers of a trained model's box head on its frozen features, to L1 in metres,
and can move the model to centred offsets (decode.xy_offset "centred").

Fitted: the offset branch's last layer (bbox_head.xy_pred.2) on the centre's x, y; the z
branch's last layer (z_pred.2) and the height row of the size branch's last layer (dim_pred.2)
on the box's bottom and top; with --hidden, the 3x3 layer (.0) of the z and/or xy branch too.

Why (docs/training.md, "Where 3D AP@0.7 is lost"): v11 trained its offsets against targets
c - round(c) in [-0.5, 0.5) through the spec's sigmoid, which cannot go below 0, so every object
whose centre lies in the lower half of its pixel's step (half of them, on each axis) was placed
at the pixel's index point, up to 0.2 m off. With --xy-offset centred the head's offsets become
sigmoid - 0.5, which reaches those targets, and xy_pred.2 is refitted to them. The vertical
terms are in plain L1 on bottom and top because balanced L1 (the training loss) pulls with a
sixth of L1's gradient at a few centimetres, where IoU 0.7 is decided.

Every other tensor keeps its bytes, so the refit head runs on exactly the features it was fitted
on, and git stores the new file as a small delta of the old one (the repository's size budget).

Input: the .npz files of tools/train/head_features.py, made with the same model file; the
procedural scenes of seeds >= --val-from are held out to pick the epoch.

  tools/train/head_refit.py --model models/kitti-car-small.safetensors \\
      --features build/refit/synth-1-2001.npz --val-from 1801 --xy-offset centred \\
      --out build/refit/model.safetensors
"""

import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _path  # noqa: F401,E402
import config as config_mod  # noqa: E402  (tools/reference)
import safetensors_np  # noqa: E402  (tools/reference)
from data import target_maker  # noqa: E402
from evaluate import DEFAULT_CLI, ROOT  # noqa: E402
from head_features import RUNTIME_OUTPUTS  # noqa: E402
from network import offset_activation  # noqa: E402  (tools/reference)

sys.path.insert(0, os.path.join(ROOT, "tools"))
from convert_checkpoint import CONFIG_KEY, ConversionError, validate_written, write_safetensors  # noqa: E402

HEAD = "bbox_head"
BRANCH_OUT = dict(zip(RUNTIME_OUTPUTS, (2, 1, 3, 2)))   # output channels of xy, z, dim, dir
HEIGHT_ROW = 2          # dim_pred's channels are l, w, h
GROUPS = {"xy": ("xy",), "vertical": ("z", "dim"), "heading": ("dir",)}   # what --fit names
ACTIVATION = {"dir": torch.tanh}   # the split head's (spec §4); xy: the config's offsets; z, dim: none


def name(branch, layer, kind):
    return f"{HEAD}.{branch}_pred.{layer}.{kind}"


def hidden(windows, w0, b0, slope):
    """A branch's 3x3 conv and LeakyReLU at the centre pixel of [N, C, 5, 5] windows (the conv
    sees the middle 3x3 of each window)."""
    return F.leaky_relu(torch.einsum("nchw,ochw->no", windows[:, :, 1:4, 1:4], w0) + b0, slope)


def last(h, w2, b2):
    return h @ w2.reshape(w2.shape[0], -1).T + b2


def load_features(paths, model_path):
    parts = [np.load(p) for p in paths]
    want = safetensors_np.file_sha256(model_path)
    for p, d in zip(paths, parts):
        if str(d["model_sha256"]) != want:
            raise SystemExit(f"{p} was made with another model file ({d['model']}) than {model_path}")
    out = {k: np.concatenate([d[k] for d in parts]) for k in ("windows", "boxes", "runtime", "scenes", "pixels")}
    out["file"] = np.concatenate([np.full(len(d["boxes"]), i) for i, d in enumerate(parts)])
    return out


class Refit:
    """The fitted tensors (a copy of the model's, trainable) and the loss in metres."""

    def __init__(self, tensors, d, cfg, groups, hidden_of, xy_offset):
        self.orig = {k: torch.from_numpy(v) for k, v in tensors.items() if k.startswith(HEAD)}
        self.windows = torch.from_numpy(d["windows"])
        self.slope = cfg.leaky_relu_slope
        boxes = d["boxes"]
        targets = target_maker(cfg)
        self.px, self.py = targets.px, targets.py
        pix = d["pixels"].astype(np.float64)
        # Targets as TargetMaker's: offsets from the positive pixel, z of the centre, height.
        cx, cy = targets.to_pixels(boxes[:, 0], boxes[:, 1])
        self.dx = torch.from_numpy(cx - pix[:, 0]).float()
        self.dy = torch.from_numpy(cy - pix[:, 1]).float()
        self.gz = torch.from_numpy(boxes[:, 2]).float()
        self.gh = torch.from_numpy(boxes[:, 5]).float()
        self.gl = torch.from_numpy(boxes[:, 3]).float()
        self.gyaw = torch.from_numpy(boxes[:, 6]).float()
        with torch.no_grad():
            self.hidden = {b: hidden(self.windows, self.orig[name(b, 0, "weight")], self.orig[name(b, 0, "bias")],
                              self.slope)
                           for b in BRANCH_OUT}
        # The groups' losses are separate terms on separate tensors, so fitting fewer groups
        # leaves the others' outputs exactly as they were.
        self.fitted = [name(b, 2, kind) for g in groups for b in GROUPS[g] for kind in ("weight", "bias")]
        for b in hidden_of:
            self.fitted += [name(b, 0, "weight"), name(b, 0, "bias")]
        self.xy_offset = xy_offset
        self.params = {k: self.orig[k].clone().requires_grad_(True) for k in self.fitted}
        # Of dim_pred.2 only the height row is fitted: length and width cost little (+0.5, +0.6).
        self.row_mask = torch.zeros(3, 1, 1, 1)
        self.row_mask[HEIGHT_ROW] = 1

    def tensor(self, key):
        return self.params.get(key, self.orig[key])

    def outputs(self, sel):
        """[n, 8] regression outputs (xy, z, dim, dir) at the objects' positive pixels, as the
        runtime's head writes them (xy after the config's offset activation)."""
        cols = []
        for b in BRANCH_OUT:
            h = self.hidden[b][sel]
            if name(b, 0, "weight") in self.params:
                h = hidden(self.windows[sel], self.tensor(name(b, 0, "weight")), self.tensor(name(b, 0, "bias")),
                           self.slope)
            w2, b2 = self.tensor(name(b, 2, "weight")), self.tensor(name(b, 2, "bias"))
            if b == "dim":   # only the height row moves
                o = self.orig
                w2 = o[name(b, 2, "weight")] + self.row_mask * (w2 - o[name(b, 2, "weight")])
                b2 = o[name(b, 2, "bias")] + self.row_mask[:, 0, 0, 0] * (b2 - o[name(b, 2, "bias")])
            o = last(h, w2, b2)
            if b == "xy":
                o = offset_activation(o, self.xy_offset)
            elif b in ACTIVATION:
                o = ACTIVATION[b](o)
            cols.append(o)
        return torch.cat(cols, 1)

    def errors(self, out, sel):
        """Per-object errors in metres: x, y, centre height, height, bottom, top, and the heading's
        as the shift of the box's ends (half the length times the angle, modulo pi: what IoU
        sees; the direction, a choice between two ends, is left to the fit's start)."""
        z, h = out[:, 2], out[:, 5]
        gz, gh = self.gz[sel], self.gh[sel]
        turn_full = torch.atan2(out[:, 7], out[:, 6]) - self.gyaw[sel]
        turn = torch.remainder(turn_full + np.pi / 2, np.pi) - np.pi / 2
        return {"x": (out[:, 0] - self.dx[sel]) * self.px, "y": (out[:, 1] - self.dy[sel]) * self.py,
                "centre height": z - gz, "height": h - gh,
                "bottom": (z - h / 2) - (gz - gh / 2), "top": (z + h / 2) - (gz + gh / 2),
                "heading end": 0.5 * self.gl[sel] * turn,
                "flipped": (torch.cos(turn_full) < 0).float()}

    def loss(self, sel, weight=None):
        e = self.errors(self.outputs(sel), sel)
        per_object = sum(e[k].abs() for k in ("x", "y", "bottom", "top", "heading end"))  # not "flipped"
        return per_object.mean() if weight is None else (per_object * weight).sum() / weight.sum()

    def anchor(self):
        return sum(((v - self.orig[k]) ** 2).sum() for k, v in self.params.items())


def report(title, refit, sel):
    with torch.no_grad():
        out = refit.outputs(sel)
        e = refit.errors(out, sel)
        h = out[:, 5].numpy()
    cells = "  ".join(f"{k} {float(v.abs().mean()):.4f}" for k, v in e.items())
    print(f"{title:>16}: mean |error| m: {cells}; height spread {np.std(h):.3f} "
          f"(labels {float(refit.gh[sel].std()):.3f})")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True)
    p.add_argument("--features", nargs="+", required=True)
    p.add_argument("--real", nargs="*", default=[],
                   help="features of real frames to fit too (tools/train/split.json's train split)")
    p.add_argument("--real-weight", type=float, default=1.0,
                   help="loss weight of each real object against a procedural one")
    p.add_argument("--report", nargs="*", default=[],
                   help="features only reported before and after (e.g. the real validation frames)")
    p.add_argument("--val-from", type=int, required=True,
                   help="procedural scenes of this seed and above are held out to pick the epoch")
    p.add_argument("--fit", nargs="+", default=list(GROUPS), choices=tuple(GROUPS),
                   help="the last layers to fit: xy (xy_pred.2), vertical (z_pred.2 and the height row "
                        "of dim_pred.2), heading (dir_pred.2)")
    p.add_argument("--hidden", nargs="*", default=[], choices=("z", "xy"),
                   help="branches whose 3x3 layer (37k floats each) is fitted too")
    p.add_argument("--xy-offset", choices=("unit", "centred"), default=None,
                   help="decode.xy_offset of the refit model (default: the model's own); the fit "
                        "regresses the offsets through that activation")
    p.add_argument("--cli", default=DEFAULT_CLI, help="centernet3d, to check that the runtime loads the output (\"\": no check)")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--anchor", type=float, default=1e-3,
                   help="weight of the squared distance to the original weights (keeps the refit near them)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    tensors, metadata = safetensors_np.read(args.model)
    config = json.loads(metadata[CONFIG_KEY])
    cfg = config_mod.parse(config)
    if cfg.head != "split" or cfg.kswarp != "paper":
        raise SystemExit(f"{args.model}: head_refit.py fits the split head of paper-form models "
                         f"(this one: head {cfg.head}, kswarp {cfg.kswarp})")
    if args.xy_offset and args.xy_offset != cfg.xy_offset and "xy" not in args.fit:
        raise SystemExit("--xy-offset changes what the offset layer must regress: fit it too (--fit xy ...)")
    d = load_features(args.features + args.real + args.report, args.model)
    kind = np.array(["procedural"] * len(args.features) + ["real"] * len(args.real)
                    + ["report"] * len(args.report))[d["file"]]
    if d["runtime"].shape[1] != sum(BRANCH_OUT.values()):
        raise SystemExit("features from another version of head_features.py; make them again")
    refit = Refit(tensors, d, cfg, args.fit, args.hidden, cfg.xy_offset)
    procedural = kind == "procedural"
    seeds = np.array([int(s) if p else -1 for s, p in zip(d["scenes"], procedural)])
    val = torch.from_numpy(np.flatnonzero(procedural & (seeds >= args.val_from)))
    train = np.flatnonzero((procedural & (seeds < args.val_from)) | (kind == "real"))
    weight = torch.from_numpy(np.where(kind == "real", args.real_weight, 1.0)).float()
    reported = torch.from_numpy(np.flatnonzero(kind == "report"))
    print(f"{len(train)} objects to fit ({int((kind == 'real').sum())} real, weight {args.real_weight}), "
          f"{len(val)} held out (procedural seeds >= {args.val_from}), {len(reported)} reported")
    if len(train) == 0 or len(val) == 0:
        raise SystemExit(f"nothing to {'fit' if len(train) == 0 else 'hold out'}: check --val-from "
                         f"{args.val_from} against the procedural features' seeds")
    with torch.no_grad():
        gap = float((refit.outputs(slice(None)) - torch.from_numpy(d["runtime"])).abs().max())
    # The copy of the branches must reproduce what the runtime computed, or the fit is of
    # something else.
    print(f"largest difference to the runtime's own outputs: {gap:.2e}")
    if gap > 1e-3:
        raise SystemExit("the branch copy does not reproduce the runtime's outputs; wrong model or features")
    report("before, fitted", refit, torch.from_numpy(train))
    report("before, held out", refit, val)
    if len(reported):
        report("before, reported", refit, reported)
    if args.xy_offset and args.xy_offset != cfg.xy_offset:
        # From here on the offsets go through the new activation: the xy fit starts from the
        # model's weights, with its boxes shifted by the change of origin until it has moved.
        config.setdefault("decode", {})["xy_offset"] = args.xy_offset
        refit.xy_offset = args.xy_offset
        print(f"decode.xy_offset {cfg.xy_offset} -> {args.xy_offset}")
        report("new offsets", refit, val)

    opt = torch.optim.Adam(list(refit.params.values()), lr=args.lr)
    with torch.no_grad():
        best = (float(refit.loss(val)), {k: v.clone() for k, v in refit.params.items()}, 0)
    print(f"epoch 0: held-out L1 (x + y + bottom + top + heading end) {best[0]:.4f} m")
    batch = 256
    for epoch in range(1, args.epochs + 1):
        perm = np.random.default_rng(args.seed + epoch).permutation(train)
        for i in range(0, len(perm), batch):
            sel = torch.from_numpy(perm[i:i + batch])
            loss = refit.loss(sel, weight[sel]) + args.anchor * refit.anchor()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            vloss = float(refit.loss(val))
        if vloss < best[0]:
            best = (vloss, {k: v.detach().clone() for k, v in refit.params.items()}, epoch)
        print(f"epoch {epoch}/{args.epochs}: held-out L1 {vloss:.4f} m{' (best)' if best[2] == epoch else ''}",
              flush=True)

    with torch.no_grad():
        for k, v in best[1].items():
            refit.params[k].copy_(v)
    report("after, fitted", refit, torch.from_numpy(train))
    report("after, held out", refit, val)
    if len(reported):
        report("after, reported", refit, reported)
    out = dict(tensors)
    for k, v in best[1].items():
        out[k] = v.numpy().astype(np.float32)
    # Only the height row of dim_pred.2 was meant to move; the others are written back bit-exact.
    for part in ("weight", "bias"):
        k = name("dim", 2, part)
        if k in best[1]:
            out[k] = tensors[k].copy()
            out[k][HEIGHT_ROW] = best[1][k].numpy()[HEIGHT_ROW]
    changed = sorted(k for k in out if not np.array_equal(out[k], tensors[k]))
    # The converter's writer (same layout: every unchanged tensor keeps its bytes, so git stores
    # the file as a small delta of the old one) and its read-back and runtime checks.
    metadata = {CONFIG_KEY: json.dumps(config, sort_keys=True),
                "centernet3d.source": f"{metadata.get('centernet3d.source', os.path.basename(args.model))}"
                                      f" + tools/train/head_refit.py"}
    try:
        write_safetensors(args.out, out, metadata)
        validate_written(args.out, config, out, check_with=args.cli or None)
    except ConversionError as e:
        raise SystemExit(f"{args.out}: {e}") from None
    print(f"wrote {args.out} (epoch {best[2]} of {args.epochs}; changed: {', '.join(changed)})")


if __name__ == "__main__":
    main()
