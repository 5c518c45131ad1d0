#!/usr/bin/env python3
"""Measures a model with the project's own runtime and evaluator (docs/training.md):

  python3 tools/train/evaluate.py --model M.safetensors|CHECKPOINT.pth --split val --out DIR
  python3 tools/train/evaluate.py --model M.safetensors --synth-seeds 900000:900200 --out DIR

Runs `centernet3d detect --format kitti` on the frames (the shared KITTI frames of a split of
tools/train/split.json, or procedural scenes made by `centernet3d synth` for a seed range),
`centernet3d eval --classes Car` on the results, and computes the share of labelled cars within
40 m found at BEV IoU >= 0.5 at the lowest score threshold with at most one false positive per
frame. Writes DIR/summary.json and prints it. A checkpoint is converted first
(tools/convert_checkpoint.py with --config).
"""

import argparse
import json
import math
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
from boxes import bev_iou  # noqa: E402
from kitti import read_calib, read_labels, read_split, shared_kitti_dir  # noqa: E402

DEFAULT_CLI = os.path.join(ROOT, "build", "release", "host", "centernet3d")


def run(cmd):
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"failed ({res.returncode}): {' '.join(cmd)}\n{res.stderr}")
    return res.stdout


def lidar_boxes(label_path, calib):
    """KITTI label/result lines (DontCare left out) -> [(type, box [7] runtime convention, score)]."""
    if not os.path.exists(label_path):
        return []
    return [(lb.type, lb.box, lb.score) for lb in read_labels(label_path, calib) if lb.type != "DontCare"]


def near_recall(frames, label_dir, result_dir, calib_of, max_range=40.0, iou=0.5, max_fp=1.0):
    """Share of labelled cars within max_range m (BEV distance) found at BEV IoU >= iou, at the
    lowest score threshold that keeps false positives (detections overlapping no Car or Van by
    iou) at or under max_fp per frame."""
    per_frame = []
    for f in frames:
        calib = calib_of(f)
        gts = [g for g in lidar_boxes(os.path.join(label_dir, f + ".txt"), calib)
               if g[0] in ("Car", "Van")]
        dets = sorted([d for d in lidar_boxes(os.path.join(result_dir, f + ".txt"), calib)
                       if d[0] == "Car"], key=lambda d: -d[2])
        ious = np.array([[bev_iou(d[1], g[1]) for g in gts] for d in dets]).reshape(len(dets), len(gts))
        per_frame.append((gts, dets, ious))
    scores = sorted({d[2] for _, dets, _ in per_frame for d in dets}, reverse=True)
    best = {"threshold": None, "found": 0, "cars": 0, "fp_per_frame": 0.0, "share": 0.0}
    for thr in scores + [math.inf]:
        fps, found, cars = 0, 0, 0
        for gts, dets, ious in per_frame:
            taken = np.zeros(len(gts), bool)
            for i, d in enumerate(dets):
                if d[2] < thr:
                    break
                cand = [j for j in range(len(gts)) if not taken[j] and ious[i, j] >= iou]
                if cand:
                    j = max(cand, key=lambda j: ious[i, j])
                    taken[j] = True
                elif not (ious[i] >= iou).any():
                    fps += 1
            for j, g in enumerate(gts):
                if g[0] == "Car" and math.hypot(g[1][0], g[1][1]) <= max_range:
                    cars += 1
                    found += int(taken[j])
        if thr is not math.inf and fps / max(len(per_frame), 1) <= max_fp:
            best = {"threshold": thr, "found": found, "cars": cars,
                    "fp_per_frame": fps / len(per_frame), "share": found / max(cars, 1)}
        elif thr is math.inf and best["threshold"] is None:
            best["cars"] = cars
    return best


# The APs (R40, Car) an accuracy record keeps: those that mean something at this model's level
# (an AP near 0 minus a margin would check nothing).
# threshold set, metric, difficulty; ".by_recall": AP_R40 at the true recall positions, recorded
# for the procedural scenes only: on the 8 validation frames one car is 1/13 of the moderate
# recall, so a single borderline match moves it by more than the margin.
RECORDED = ["loose.bev.easy", "loose.bev.moderate", "loose.bev.hard", "loose.3d.moderate",
            "official.bev.moderate", "official.3d.moderate"]
RECORDED_PROCEDURAL = ["loose.bev.moderate.by_recall", "official.3d.moderate.by_recall"]
MARGIN_AP = 5.0


def record_accuracy(path, name, car_ap, synth_seeds):
    rec = json.load(open(path)) if os.path.exists(path) else {}
    rec["margin_ap"] = MARGIN_AP
    rec["comment"] = ("AP_R40 of Car measured by tools/train/evaluate.py --record (docs/training.md); "
                      "tests/trained_model_test.sh requires at least these minus margin_ap")
    if synth_seeds:
        a, b = (int(v) for v in synth_seeds.split(":"))
        rec["synth_first_seed"], rec["synth_scenes"] = a, b - a
    levels = ["easy", "moderate", "hard"]
    def recorded(key):
        threshold_set, metric, difficulty, *by_recall = key.split(".")
        field = "ap_r40_by_recall" if by_recall else "ap_r40"
        return round(car_ap[threshold_set][metric][field][levels.index(difficulty)], 2)
    rec[name] = {k: recorded(k) for k in RECORDED + (RECORDED_PROCEDURAL if synth_seeds else [])}
    with open(path, "w") as f:
        json.dump(rec, f, indent=1)
        f.write("\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True)
    p.add_argument("--config", default=os.path.join(ROOT, "models", "kitti-car-small.json"),
                   help="config for converting a checkpoint")
    p.add_argument("--split", default=None, help="a split of tools/train/split.json")
    p.add_argument("--synth-seeds", default=None, help="A:B, procedural scenes of seeds A..B-1")
    p.add_argument("--out", required=True)
    p.add_argument("--threshold", default="0.05", help="score threshold of detect (AP needs low ones)")
    p.add_argument("--cli", default=DEFAULT_CLI)
    p.add_argument("--record", default=None,
                   help="write these APs into this accuracy record (models/NAME.accuracy.json), "
                        "which tests/trained_model_test.sh checks the model against")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    model = args.model
    if model.endswith(".pth"):
        model = os.path.join(args.out, "model.safetensors")
        run([sys.executable, os.path.join(ROOT, "tools", "convert_checkpoint.py"), args.model, model,
             "--config", args.config])
    points = os.path.join(args.out, "points")
    os.makedirs(points, exist_ok=True)
    for f in os.listdir(points):
        os.unlink(os.path.join(points, f))
    if args.synth_seeds:
        a, b = (int(v) for v in args.synth_seeds.split(":"))
        scene_dir = os.path.join(args.out, "scenes")
        for sub in ("labels", "calib"):
            os.makedirs(os.path.join(scene_dir, sub), exist_ok=True)
        frames = [f"{s:06d}" for s in range(a, b)]
        for s, f in zip(range(a, b), frames):
            run([args.cli, "synth", "--seed", str(s), "--output", os.path.join(points, f + ".bin"),
                 "--labels", os.path.join(scene_dir, "labels", f + ".txt"),
                 "--calib", os.path.join(scene_dir, "calib", f + ".txt")])
        label_dir, calib_dir, image_size = (os.path.join(scene_dir, "labels"),
                                            os.path.join(scene_dir, "calib"), "1242,375")
    else:
        kitti = shared_kitti_dir()
        frames = read_split(args.split or "val")
        for f in frames:
            os.symlink(os.path.join(kitti, "velodyne_reduced", f + ".bin"), os.path.join(points, f + ".bin"))
        label_dir, calib_dir = os.path.join(kitti, "label_2"), os.path.join(kitti, "calib")
        image_size = os.path.join(kitti, "image_sizes.txt")
    results = os.path.join(args.out, "results")
    os.makedirs(results, exist_ok=True)
    for f in os.listdir(results):
        os.unlink(os.path.join(results, f))
    run([args.cli, "detect", "--model", model, "--points", points, "--format", "kitti", "--calib",
         calib_dir, "--image-size", image_size, "--output", results, "--threshold", args.threshold])
    ap_json = os.path.join(args.out, "ap.json")
    table = run([args.cli, "eval", "--labels", label_dir, "--detections", results, "--frames",
                 ",".join(frames), "--classes", "Car", "--output", ap_json])
    with open(os.path.join(args.out, "eval.txt"), "w") as f:
        f.write(table)
    ap = json.load(open(ap_json))["classes"]["Car"]
    near = near_recall(frames, label_dir, results,
                       lambda f: read_calib(os.path.join(calib_dir, f + ".txt")))
    summary = {
        "model": os.path.abspath(model), "frames": len(frames),
        "cars_by_difficulty": ap["num_ground_truth"],
        "bev_ap_r40_iou0.5": ap["loose"]["bev"]["ap_r40"], "3d_ap_r40_iou0.7": ap["official"]["3d"]["ap_r40"],
        "bev_ap_r40_iou0.7": ap["official"]["bev"]["ap_r40"], "3d_ap_r40_iou0.5": ap["loose"]["3d"]["ap_r40"],
        # With fewer than 41 cars per difficulty the devkit's AP_R40 cannot reach 100 (its
        # ceiling); AP_R40 at the true recall positions has no such limit (docs/evaluation.md).
        "ap_r40_ceiling": ap["official"]["3d"]["ap_r40_ceiling"],
        "bev_ap_r40_iou0.5_by_recall": ap["loose"]["bev"]["ap_r40_by_recall"],
        "3d_ap_r40_iou0.7_by_recall": ap["official"]["3d"]["ap_r40_by_recall"],
        "bev_ap_r40_iou0.7_by_recall": ap["official"]["bev"]["ap_r40_by_recall"],
        "cars_within_40m_found": near,
    }
    if args.record:
        record_accuracy(args.record, "procedural" if args.synth_seeds else "kitti_val", ap,
                        args.synth_seeds)
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    for k, v in summary.items():
        print(f"{k}: {json.dumps(v)}")


if __name__ == "__main__":
    main()
