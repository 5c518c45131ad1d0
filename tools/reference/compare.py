#!/usr/bin/env python3
"""Parity of `centernet3d detect --dump` against the reference (issue 7 tolerances).

  compare.py --model M --ref-dump R.safetensors --ref-boxes R.json \
             --dump D.safetensors --boxes D.json [--json out.json]

Tensors: max |diff| <= 1e-4 * max |reference| per tensor (the worst ratio is reported).
Code-form KSWarp truncates corner coordinates, so a pixel whose corner lands within 1e-3 px of
an integer in the reference may legitimately read another cell: such pixels are counted and
allowed up to 1e-4 of the map; any other mismatch fails.
Paper-form KSWarp is ill-conditioned where the direction pair is short: the heading, hence the
corners, then move far for a rounding-level change of the direction head. Pixels whose
condition number (paper_dir_condition, from the reference's own heads) times DIR_ERROR exceeds
the tolerance are flagged; mismatches on flagged pixels are counted and allowed up to 1e-4 of the
map, and even there the reference's KSWarp applied to the runtime's own heads must give the
runtime's confidence within 1e-4 x max; any other mismatch fails. The share of flagged pixels
is reported.
Boxes: the same detections in the same order (class and cell), up to ties (reference scores
within the score tolerance of each other, in either order or across the top-K cut: counted),
scores within 1e-4, box
parameters within 1e-3 m / 1e-3 rad (yaw compared modulo 2 pi), velocities within 1e-3 m/s.
Exit status 0 when everything is within tolerance, 1 otherwise.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import config as config_mod  # noqa: E402
import safetensors_np  # noqa: E402

REL = 1e-4
NEAR_INT_PX = 1e-3
BOUNDARY_SHARE = 1e-4
DIR_ERROR = 1e-5
SCORE_TOL = 1e-4
BOX_TOL = 1e-3


def near_integer_pixels(ref, cfg, R):
    """Mask [H, W] of pixels where some code-form corner coordinate is within NEAR_INT_PX of an
    integer (computed from the reference's own head outputs)."""
    import torch
    import network
    heads = {k: torch.from_numpy(v) for k, v in ref.items()
             if k in ("center", "corner", "xy", "z", "dim", "dir", "reg")}
    _, _, xs, ys = network.box_pixels(heads, cfg, R)
    d = [torch.abs(a - torch.round(a)) for a in (xs, ys)]
    return ((d[0] < NEAR_INT_PX) | (d[1] < NEAR_INT_PX)).any(dim=0).numpy()


def _heads(dump):
    import torch
    return {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)) for k, v in dump.items()
            if k in ("center", "corner", "xy", "z", "dim", "dir", "reg", "vel")}


def paper_dir_condition(ref, cfg, R):
    """Per pixel [H, W]: the relative condition number of the paper-form confidence with
    respect to the direction pair, from the reference's own head outputs,

        kappa = max over classes k of (|d conf_k / d cos| + |d conf_k / d sin|) * max|dir| / max|conf|,

    the derivatives taken exactly (autograd through network.kswarp; a pixel's confidence depends
    on its own direction pair only). An error of e * max|dir| in each direction component moves
    the confidence by about kappa * e * max|conf|, to first order. kappa is large where
    |(cos, sin)| is small (theta = atan2(sin, cos) moves by ~e / |(cos, sin)|) and the box is
    long, since the corners then sweep far per radian. +inf where the derivative is undefined
    (a direction pair of exactly (0, 0))."""
    import torch
    import network
    heads = _heads(ref)
    key, sl = ("reg", slice(6, 8)) if "reg" in heads else ("dir", slice(0, 2))
    worst = None
    for k in range(heads["center"].shape[0]):
        src = heads[key].clone().requires_grad_(True)
        h = dict(heads)
        h[key] = src
        (g,) = torch.autograd.grad(network.kswarp(h, cfg, R)[k].sum(), src)
        s = torch.nan_to_num(g[sl].abs().sum(dim=0), nan=math.inf)
        worst = s if worst is None else torch.maximum(worst, s)
    dir_max = float(heads[key][sl].abs().max())
    conf_max = float(np.abs(ref["confidence"]).max())
    return worst.numpy() * dir_max / max(conf_max, 1e-30)


def ill_conditioned_pixels(ref, cfg, R):
    """Mask [H, W] of paper-form pixels where a direction error of DIR_ERROR x max|dir| (the
    order of the rounding-level differences between two float32 implementations of the layers
    before it) can by itself move the confidence beyond its tolerance: kappa * DIR_ERROR > REL."""
    return paper_dir_condition(ref, cfg, R) * DIR_ERROR > REL


def kswarp_of(dump, cfg, R):
    """The reference's KSWarp (network.kswarp) applied to another dump's head outputs."""
    import network
    with __import__("torch").no_grad():
        return network.kswarp(_heads(dump), cfg, R).numpy()


def compare_tensors(ref, got, cfg):
    rows, ok = [], True
    for name, r in ref.items():
        if name not in got:
            rows.append({"tensor": name, "status": "missing in the runtime dump"})
            ok = False
            continue
        g = got[name].astype(np.float32)
        if name == "voxel_coords" and g.shape != r.shape and g.shape[1] == r.shape[1] - 1:
            r = r[:, 1:]  # runtime dumps (z, y, x) without the batch column
        if g.shape != r.shape:
            rows.append({"tensor": name, "status": f"shape {list(g.shape)} != {list(r.shape)}"})
            ok = False
            continue
        scale = float(np.abs(r).max()) if r.size else 0.0
        diff = np.abs(g - r)
        worst = float(diff.max()) if r.size else 0.0
        ratio = worst / scale if scale > 0 else (0.0 if worst == 0 else math.inf)
        row = {"tensor": name, "shape": list(r.shape), "max_abs_diff": worst,
               "max_abs_ref": scale, "ratio": ratio}
        if name == "confidence" and cfg.kswarp in ("code", "paper"):
            D, H, W = cfg.grid
            R = W // r.shape[2]
            bad = (diff > REL * scale).any(axis=0)
            if cfg.kswarp == "code":
                # Excused: a corner within NEAR_INT_PX of an integer (computed only when needed).
                excusable = near_integer_pixels(ref, cfg, R) if bad.any() else np.zeros_like(bad)
            else:
                # Excused: an ill-conditioned heading (always computed: its share is reported).
                excusable = ill_conditioned_pixels(ref, cfg, R)
                row["flagged_share"] = float(excusable.mean())
            excused = bad & excusable
            other = bad & ~excusable
            share = float(excused.sum()) / bad.size
            row.update({"excused_pixels": int(excused.sum()), "excused_share": share,
                        "excused_kind": "near-integer corner" if cfg.kswarp == "code" else "ill-conditioned heading",
                        "other_mismatched_pixels": int(other.sum())})
            masked = diff[:, ~excused] if (~excused).any() else np.zeros(1)
            row["ratio_outside_excused"] = float(masked.max()) / scale
            ok_row = bool(other.sum() == 0 and share <= BOUNDARY_SHARE)
            # The excused pixels are still checked: the reference's KSWarp on the runtime's own
            # head outputs must give the runtime's confidence within the tolerance everywhere
            # (this removes the heads' rounding-level differences, which those pixels amplify).
            # Paper form only: in the code form the same inputs can still truncate differently.
            res = np.abs(kswarp_of(got, cfg, R) - g)
            row["ratio_kswarp_on_runtime_heads"] = float(res.max()) / scale
            if cfg.kswarp == "paper":
                ok_row &= bool(res.max() <= REL * scale)
            row["pass"] = ok_row
        else:
            row["pass"] = bool(ratio <= REL)
        ok &= row["pass"]
        rows.append(row)
    return ok, rows


def cell_of(box, cfg, R):
    col = math.floor((box["x"] - cfg.point_range[0]) / (R * cfg.voxel_size[0]))
    row = math.floor((box["y"] - cfg.point_range[1]) / (R * cfg.voxel_size[1]))
    return box["class"], row, col


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _cell(box, cfg, R):
    if "cell" not in box:
        return cell_of(box, cfg, R)
    c = box["cell"]
    return (cfg.classes[c["class"]] if isinstance(c["class"], int) else c["class"], c["row"], c["col"])


def _is_peak(conf, cl, row, col, threshold):
    """The peak rule of spec section 5 at one pixel of conf [C, H, W]."""
    window = conf[cl, max(row - 1, 0):row + 2, max(col - 1, 0):col + 2]
    return bool(conf[cl, row, col] == window.max() and conf[cl, row, col] > threshold)


def compare_boxes(ref, got, cfg, R, ref_conf=None):
    """The same detections in the same order, then their values within tolerance.

    Without ref_conf: position i of both lists must be the same cell. With ref_conf (the
    reference's confidence map [C, H, W]) two detections whose reference scores are within
    SCORE_TOL of each other are a tie, which the score tolerance cannot order: position i may hold
    another cell if that cell's reference confidence is within SCORE_TOL of the reference's score
    at position i, and the cell is a detection of the reference too, or (at the top-K cut) a peak of
    the reference's map that the reference left out. Each such position is counted ("tied");
    every other difference fails. Values are compared cell by cell."""
    problems = []
    if len(ref) != len(got):
        problems.append(f"{len(got)} boxes, reference has {len(ref)}")
    ca = [_cell(a, cfg, R) for a in ref]
    cb = [_cell(b, cfg, R) for b in got]
    ref_at = {c: i for i, c in enumerate(ca)}
    cell_problems, tied = 0, 0
    worst = {"score": 0.0, "box": 0.0, "yaw": 0.0}
    for j, c in enumerate(cb[:len(ca)]):
        if c != ca[j]:
            ok_tie = False
            if ref_conf is not None:
                k = cfg.classes.index(c[0])
                score = float(ref_conf[k, c[1], c[2]])
                ok_tie = (abs(score - ref[j]["score"]) <= SCORE_TOL
                          and (c in ref_at or _is_peak(ref_conf, k, c[1], c[2], cfg.score_threshold)))
            if ok_tie:
                tied += 1
                worst["tie_gap"] = max(worst.get("tie_gap", 0.0), abs(score - ref[j]["score"]))
            else:
                cell_problems += 1
                if cell_problems <= 5:
                    problems.append(f"box {j}: cell {c} != reference {ca[j]}")
        if c not in ref_at:
            continue
        a, b = ref[ref_at[c]], got[j]
        worst["score"] = max(worst["score"], abs(a["score"] - b["score"]))
        worst["box"] = max(worst["box"], max(abs(a[k] - b[k]) for k in ("x", "y", "z", "l", "w", "h")))
        worst["yaw"] = max(worst["yaw"], angle_diff(a["yaw"], b["yaw"]))
        if ("vx" in a) != ("vx" in b):
            problems.append(f"box {j}: velocity {'missing' if 'vx' in a else 'not in the reference'}")
        elif "vx" in a:
            worst["velocity"] = max(worst.get("velocity", 0.0), abs(a["vx"] - b["vx"]), abs(a["vy"] - b["vy"]))
    if cell_problems > 5:
        problems.append(f"... {cell_problems} boxes in another cell or order in all")
    if worst["score"] > SCORE_TOL:
        problems.append(f"score diff {worst['score']:.3g} > {SCORE_TOL}")
    if worst["box"] > BOX_TOL or worst["yaw"] > BOX_TOL:
        problems.append(f"box diff {worst['box']:.3g} m / {worst['yaw']:.3g} rad > {BOX_TOL}")
    if worst.get("velocity", 0.0) > BOX_TOL:
        problems.append(f"velocity diff {worst['velocity']:.3g} m/s > {BOX_TOL}")
    return not problems, {"count": len(ref), "tied": tied, "worst": worst, "problems": problems}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--ref-dump", required=True)
    ap.add_argument("--ref-boxes", required=True)
    ap.add_argument("--dump", required=True)
    ap.add_argument("--boxes", required=True)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    _, meta = safetensors_np.read(a.model)
    cfg = config_mod.parse(meta[config_mod.CONFIG_KEY])
    ref, _ = safetensors_np.read(a.ref_dump)
    got, _ = safetensors_np.read(a.dump)
    ok_t, rows = compare_tensors(ref, got, cfg)
    R = cfg.grid[2] // ref["confidence"].shape[2]
    with open(a.ref_boxes) as f:
        rb = json.load(f)["boxes"]
    with open(a.boxes) as f:
        gb = json.load(f)
    gb = gb["boxes"] if isinstance(gb, dict) else gb[0]["boxes"]
    ok_b, boxes = compare_boxes(rb, gb, cfg, R, ref["confidence"])
    for r in rows:
        extra = ""
        if "excused_pixels" in r:
            extra = (f"  {r['excused_kind']} pixels {r['excused_pixels']} ({r['excused_share']:.2e}),"
                     f" other {r['other_mismatched_pixels']}, ratio elsewhere {r['ratio_outside_excused']:.2e},"
                     f" KSWarp on the runtime's heads {r['ratio_kswarp_on_runtime_heads']:.2e}"
                     + (f", flagged {r['flagged_share']:.2e} of the map" if "flagged_share" in r else ""))
        print(f"{'ok  ' if r.get('pass') else 'FAIL'} {r['tensor']:16s} "
              + (f"ratio {r['ratio']:.2e} (max|diff| {r['max_abs_diff']:.3g}, max|ref| {r['max_abs_ref']:.3g})"
                 if "ratio" in r else r["status"]) + extra)
    print(f"{'ok  ' if ok_b else 'FAIL'} boxes            {boxes['count']} boxes ({boxes['tied']} tied"
          + (f", reference scores {boxes['worst']['tie_gap']:.1e} apart" if boxes["tied"] else "") + "), worst score "
          f"{boxes['worst']['score']:.2e}, box {boxes['worst']['box']:.2e} m, yaw {boxes['worst']['yaw']:.2e} rad"
          + (f", velocity {boxes['worst']['velocity']:.2e} m/s" if "velocity" in boxes["worst"] else "")
          + "".join("\n     " + p for p in boxes["problems"]))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"tensors": rows, "boxes": boxes, "pass": ok_t and ok_b}, f, indent=1)
    return 0 if ok_t and ok_b else 1


if __name__ == "__main__":
    sys.exit(main())
