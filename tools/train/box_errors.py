#!/usr/bin/env python3
"""Where a model's 3D boxes lose IoU, on an `evaluate.py --synth-seeds` output folder:

  python3 tools/train/box_errors.py build/eval/synth [--cli build/release/host/centernet3d]

1. Errors of the matched cars (detections with score >= 0.3 matched to a labelled Car within 40 m
   at BEV IoU >= 0.5): mean and mean |error| of each box parameter, of the box's bottom and top,
   and the spread of the predictions against the labels' (a regression that does not follow the
   labels has a much smaller spread than they do).
2. What-if APs: Car 3D AP|R40 @0.7 when every detection matched to a labelled car (BEV IoU >= 0.5,
   any score) takes one group of its parameters from the label and keeps the rest, measured with
   the project's own `centernet3d eval`. The difference to the model's own AP is what that group's
   errors cost.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from boxes import bev_iou  # noqa: E402
from evaluate import DEFAULT_CLI, run  # noqa: E402
from kitti import read_calib, read_labels  # noqa: E402

# KITTI label columns: type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]; (x, y, z) is the
# bottom centre in the camera frame, y down.
H, W, L, X, Y, Z, RY = 8, 9, 10, 11, 12, 13, 14


def _replace_height(det, gt):
    centre_y = float(det[Y]) - float(det[H]) / 2   # keep the predicted centre
    det[H] = gt[H]
    det[Y] = f"{centre_y + float(gt[H]) / 2:.2f}"


def _replace(*columns):
    def edit(det, gt):
        for c in columns:
            det[c] = gt[c]
    return edit


WHAT_IF = [("height (centre kept)", _replace_height), ("height and centre height", _replace(H, Y)),
           ("length", _replace(L)), ("width", _replace(W)), ("centre x, y", _replace(X, Z)),
           ("heading", _replace(RY)), ("all but the heading", _replace(H, W, L, X, Y, Z))]


def best_match(det_box, gts):
    ious = [bev_iou(det_box, g.box) for _, g in gts]
    if not ious or max(ious) < 0.5:
        return None
    return int(np.argmax(ious))


def load(folder):
    """-> [(frame, [(det columns, det label, index of its label or None)],
    [(label columns, label)])], Cars only; a detection's label is the labelled car it overlaps
    most in BEV, if by 0.5 or more."""
    scenes = os.path.join(folder, "scenes")
    if not os.path.isdir(scenes):
        raise SystemExit(f"{folder}: no scenes/ folder (run evaluate.py --synth-seeds A:B --out {folder})")
    frames = []
    for name in sorted(f for f in os.listdir(os.path.join(folder, "results")) if f.endswith(".txt")):
        calib = read_calib(os.path.join(scenes, "calib", name))

        def cars(path):
            lines = [line.split() for line in open(path) if len(line.split()) >= 15]
            labels = read_labels(path, calib)   # the same lines, in order
            return [(cols, lb) for cols, lb in zip(lines, labels) if lb.type == "Car"]
        gts = cars(os.path.join(scenes, "labels", name))
        dets = [(cols, d, best_match(d.box, gts)) for cols, d in cars(os.path.join(folder, "results", name))]
        frames.append((name, dets, gts))
    return frames


def error_table(frames):
    pred, true = [], []
    for _, dets, gts in frames:
        for _, d, j in dets:
            if d.score >= 0.3 and j is not None and math.hypot(*gts[j][1].box[:2]) <= 40:
                pred.append(d.box)
                true.append(gts[j][1].box)
    p, t = np.array(pred).reshape(-1, 7), np.array(true).reshape(-1, 7)
    print(f"{len(p)} matched cars (score >= 0.3, BEV IoU >= 0.5, within 40 m)")
    print(f"{'parameter':<14}{'mean error':>11}{'mean |error|':>13}{'p90 |error|':>12}"
          f"{'spread (labels)':>17}{'spread (pred.)':>16}")
    columns = {"x": p[:, 0] - t[:, 0], "y": p[:, 1] - t[:, 1], "centre height": p[:, 2] - t[:, 2],
               "length": p[:, 3] - t[:, 3], "width": p[:, 4] - t[:, 4], "height": p[:, 5] - t[:, 5],
               "bottom": (p[:, 2] - p[:, 5] / 2) - (t[:, 2] - t[:, 5] / 2),
               "top": (p[:, 2] + p[:, 5] / 2) - (t[:, 2] + t[:, 5] / 2),
               "heading mod pi": (p[:, 6] - t[:, 6] + math.pi / 2) % math.pi - math.pi / 2}
    spreads = {"centre height": 2, "length": 3, "width": 4, "height": 5}
    for name, e in columns.items():
        spread = (f"{t[:, spreads[name]].std():>17.3f}{p[:, spreads[name]].std():>16.3f}"
                  if name in spreads else "")
        print(f"{name:<14}{e.mean():>+11.3f}{np.abs(e).mean():>13.3f}"
              f"{np.percentile(np.abs(e), 90):>12.3f}{spread}")


def ap_3d(ap_json):
    return json.load(open(ap_json))["classes"]["Car"]["official"]["3d"]["ap_r40"]


def evaluate(cli, folder, results, frames):
    out = os.path.join(results, "ap.json")
    run([cli, "eval", "--labels", os.path.join(folder, "scenes", "labels"), "--detections", results,
         "--frames", ",".join(f[:-4] for f, _, _ in frames), "--classes", "Car", "--output", out])
    return ap_3d(out)


def what_if(cli, folder, frames):
    work = os.path.join(folder, "what-if")
    base = ap_3d(os.path.join(folder, "ap.json"))   # evaluate.py's own, of these results
    print("\n3D AP|R40 @0.7 (easy / moderate / hard) with one group taken from the labels:")
    print(f"{'model as it is':<28}{base[0]:>6.1f} /{base[1]:>5.1f} /{base[2]:>5.1f}")
    for name, edit in WHAT_IF:
        results = os.path.join(work, name.replace(" ", "-").replace(",", ""))
        os.makedirs(results, exist_ok=True)
        for frame, dets, gts in frames:
            with open(os.path.join(results, frame), "w") as f:
                for cols, _, j in dets:
                    cols = list(cols)
                    if j is not None:
                        edit(cols, gts[j][0])
                    f.write(" ".join(cols) + "\n")
        ap = evaluate(cli, folder, results, frames)
        print(f"{name:<28}{ap[0]:>6.1f} /{ap[1]:>5.1f} /{ap[2]:>5.1f}   moderate {ap[1] - base[1]:+.1f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", help="an evaluate.py --synth-seeds --out folder")
    p.add_argument("--cli", default=DEFAULT_CLI)
    args = p.parse_args(argv)
    frames = load(args.folder)
    error_table(frames)
    what_if(args.cli, args.folder, frames)


if __name__ == "__main__":
    main()
