#!/usr/bin/env python3
"""Cross-check `centernet3d eval` against the two KITTI evaluators in use, run by hand, not in CI.

    make     writes a test set: ground truth (synthetic frames, or a real label_2 folder) and
             detections made from it by perturbing, dropping, duplicating and adding boxes
    port     runs the common Python port (kitti_object_eval_python of OpenPCDet: eval.py,
             kitti_common.py, rotate_iou.py in --port DIR) on that set; its rotated IoU is a CUDA
             kernel, run here on the CPU by numba's CUDA simulator (NUMBA_ENABLE_CUDASIM=1)
    devkit   reads the plot files the official devkit (evaluate_object_3d_offline) wrote
    ours     flattens the JSON of `centernet3d eval --output`
    compare  prints the largest differences between two flattened result files

Every result becomes {"Car/official/bev/moderate/r40": AP, ...}. Needs numpy (and numba for
`port`). Neither reference tool is part of this repository; docs/evaluation.md says where the
ones used came from and what the comparison gave.
"""
import argparse
import json
import math
import os
import pathlib
import random
import sys

CLASSES = ["Car", "Pedestrian", "Cyclist"]
DIFFICULTIES = ["easy", "moderate", "hard"]
SETS = ["official", "loose"]

# Typical (h, w, l) per class, metres.
DIMS = {"Car": (1.53, 1.63, 3.88), "Van": (2.2, 1.9, 5.1), "Truck": (3.2, 2.6, 10.0),
        "Pedestrian": (1.76, 0.66, 0.84), "Person_sitting": (1.27, 0.54, 0.80),
        "Cyclist": (1.74, 0.60, 1.76), "Tram": (3.5, 2.5, 15.0), "Misc": (1.9, 1.5, 3.6)}
TYPES = [("Car", 48), ("Pedestrian", 14), ("Cyclist", 9), ("Van", 7), ("Person_sitting", 3),
         ("Truck", 4), ("Misc", 2), ("Tram", 1), ("DontCare", 12)]
FOCAL, CU, CV = 721.5, 609.6, 172.9


def line(o, score=None):
    f = lambda v: "%.2f" % v
    cols = [o["type"], f(o["truncated"]), str(o["occluded"]), f(o["alpha"])]
    cols += [f(v) for v in o["bbox"]] + [f(v) for v in o["dims"]] + [f(v) for v in o["loc"]]
    cols.append(f(o["ry"]))
    if score is not None:
        cols.append("%.4f" % score)
    return " ".join(cols)


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def image_box(loc, dims):
    """A rough projection of the 3D box's extent (good enough for matching 2D and 3D sizes)."""
    x, y, z = loc
    h, w, l = dims
    half = 0.5 * math.hypot(w, l)
    u0, u1 = CU + FOCAL * (x - half) / z, CU + FOCAL * (x + half) / z
    v0, v1 = CV + FOCAL * (y - h) / z, CV + FOCAL * y / z
    return [max(0.0, u0), max(0.0, v0), min(1241.0, u1), min(374.0, v1)]


def random_object(rng):
    kind = rng.choices([t for t, _ in TYPES], [w for _, w in TYPES])[0]
    if kind == "DontCare":
        u, v = rng.uniform(0, 1100), rng.uniform(120, 250)
        return {"type": "DontCare", "truncated": -1, "occluded": -1, "alpha": -10,
                "bbox": [u, v, u + rng.uniform(10, 140), v + rng.uniform(8, 60)],
                "dims": [-1, -1, -1], "loc": [-1000, -1000, -1000], "ry": -10}
    h, w, l = (d * rng.uniform(0.9, 1.1) for d in DIMS[kind])
    z = rng.uniform(4, 60)
    x = rng.uniform(-0.6, 0.6) * z
    y = rng.uniform(1.4, 1.9)
    ry = rng.uniform(-math.pi, math.pi)
    o = {"type": kind, "dims": [h, w, l], "loc": [x, y, z], "ry": ry,
         "alpha": wrap(ry - math.atan2(x, z)),
         "occluded": rng.choices([0, 1, 2, 3], [55, 25, 15, 5])[0],
         "truncated": rng.choice([0.0] * 12 + [0.1, 0.15, 0.2, 0.3, 0.31, 0.45, 0.5, 0.6, 0.8])}
    o["bbox"] = image_box(o["loc"], o["dims"])
    return o


def avoid_height_limits(o):
    """The devkit copy used ignores ground truth under (<) 40 / 25 px, the Python port and this
    project at (<=) it: keep ground truth off the two limits so that both agree."""
    top, bottom = round(o["bbox"][1], 2), round(o["bbox"][3], 2)
    if abs((bottom - top) - 40.0) < 0.005 or abs((bottom - top) - 25.0) < 0.005:
        o["bbox"][3] += 0.01


def perturb(o, rng, big):
    d = dict(o)
    s = 0.5 if big else 0.12
    d["loc"] = [o["loc"][0] + rng.gauss(0, s), o["loc"][1] + rng.gauss(0, s / 2),
                o["loc"][2] + rng.gauss(0, s * 1.5)]
    d["dims"] = [v * rng.uniform(0.93, 1.07) for v in o["dims"]]
    turn = rng.gauss(0, 0.08) + (math.pi if rng.random() < 0.05 else 0.0)
    d["ry"] = wrap(o["ry"] + turn)
    d["alpha"] = wrap(o["alpha"] + turn)
    wpx, hpx = o["bbox"][2] - o["bbox"][0], o["bbox"][3] - o["bbox"][1]
    j = 0.08 if big else 0.03
    d["bbox"] = [o["bbox"][0] + rng.gauss(0, j) * wpx, o["bbox"][1] + rng.gauss(0, j) * hpx,
                 o["bbox"][2] + rng.gauss(0, j) * wpx, o["bbox"][3] + rng.gauss(0, j) * hpx]
    if d["bbox"][2] <= d["bbox"][0] + 1:
        d["bbox"][2] = d["bbox"][0] + 2
    if d["bbox"][3] <= d["bbox"][1] + 1:
        d["bbox"][3] = d["bbox"][1] + 2
    d["truncated"], d["occluded"] = -1, -1
    return d


def detections_for(gt, rng):
    dets = []
    for o in gt:
        if o["type"] == "DontCare":
            # Now and then a false detection inside a DontCare region.
            if rng.random() < 0.3:
                b = o["bbox"]
                u0 = rng.uniform(b[0], (b[0] + b[2]) / 2)
                v0 = rng.uniform(b[1], (b[1] + b[3]) / 2)
                c = rng.choice(CLASSES)
                fake = random_object(rng)
                while fake["type"] == "DontCare":
                    fake = random_object(rng)
                fake.update(type=c, truncated=-1, occluded=-1,
                            bbox=[u0, v0, rng.uniform(u0 + 1, b[2] + 5), rng.uniform(v0 + 1, b[3] + 5)])
                dets.append((fake, rng.uniform(0.05, 0.7)))
            continue
        if rng.random() < 0.15:
            continue  # missed
        d = perturb(o, rng, big=rng.random() < 0.2)
        if d["type"] == "Van" and rng.random() < 0.5:
            d["type"] = "Car"
        if d["type"] == "Person_sitting" and rng.random() < 0.5:
            d["type"] = "Pedestrian"
        score = min(0.999, max(0.001, rng.gauss(0.7, 0.2)))
        dets.append((d, score))
        if rng.random() < 0.08:  # a duplicate with a lower score
            dets.append((perturb(o, rng, big=False), score * rng.uniform(0.3, 0.99)))
    for _ in range(rng.choice([0, 0, 1, 1, 2, 3])):  # false positives anywhere
        fake = random_object(rng)
        while fake["type"] == "DontCare":
            fake = random_object(rng)
        fake["type"] = rng.choice(CLASSES)
        fake["truncated"], fake["occluded"] = -1, -1
        dets.append((fake, rng.uniform(0.01, 0.9)))
    return dets


def read_labels(path):
    objects = []
    for text in pathlib.Path(path).read_text().splitlines():
        c = text.split()
        if not c:
            continue
        v = [float(t) for t in c[1:]]
        objects.append({"type": c[0], "truncated": v[0], "occluded": int(v[1]), "alpha": v[2],
                        "bbox": v[3:7], "dims": v[7:10], "loc": v[10:13], "ry": v[13]})
    return objects


def cmd_make(args):
    rng = random.Random(args.seed)
    out = pathlib.Path(args.out)
    for sub in ("label_2", "results/data", "ours"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    if args.real:
        ids = sorted(p.stem for p in pathlib.Path(args.real).glob("*.txt"))
        frames = [(i, read_labels(pathlib.Path(args.real) / (i + ".txt"))) for i in ids]
    else:
        frames = []
        for n in range(args.frames):
            gt = [random_object(rng) for _ in range(rng.choice(range(0, 14)))]
            for o in gt:
                if o["type"] != "DontCare":
                    avoid_height_limits(o)
            frames.append(("%06d" % n, gt))
    without_file = 0
    for fid, gt in frames:
        (out / "label_2" / (fid + ".txt")).write_text("".join(line(o) + "\n" for o in gt))
        dets = detections_for(gt, rng)
        text = "".join(line(d, s) + "\n" for d, s in dets)
        # The reference tools read a file per frame; ours is left without the empty ones, which
        # it reads as "no detections".
        (out / "results/data" / (fid + ".txt")).write_text(text)
        if text:
            (out / "ours" / (fid + ".txt")).write_text(text)
        else:
            without_file += 1
    (out / "frames.txt").write_text("".join(f + "\n" for f, _ in frames))
    print("wrote %d frames (%d without detections) to %s" % (len(frames), without_file, out))


def cmd_port(args):
    os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
    import types
    sys.modules.setdefault("skimage", types.ModuleType("skimage"))  # imported, never used
    sys.modules["skimage"].io = None
    port = pathlib.Path(args.port).resolve()
    sys.path.insert(0, str(port.parent))
    import importlib
    pkg = importlib.import_module(port.name)
    kitti = importlib.import_module(port.name + ".kitti_common")
    ev = importlib.import_module(port.name + ".eval")
    import numpy as np
    ids = [int(t) for t in pathlib.Path(args.frames).read_text().split()]
    gt = kitti.get_label_annos(args.labels, ids)
    dt = kitti.get_label_annos(args.detections, ids)
    # The port's own threshold table, for Car, Pedestrian, Cyclist.
    official = np.array([[0.7, 0.5, 0.5], [0.7, 0.5, 0.5], [0.7, 0.5, 0.5]])
    loose = np.array([[0.7, 0.5, 0.5], [0.5, 0.25, 0.25], [0.5, 0.25, 0.25]])
    min_overlaps = np.stack([official, loose], axis=0)
    r = ev.do_eval(gt, dt, [0, 1, 2], min_overlaps, compute_aos=True)
    names = ["bbox", "bev", "3d", "aos"]
    flat = {}
    for k, (r11, r40) in enumerate(zip(r[0:4], r[4:8])):
        for c, cls in enumerate(CLASSES):
            for d, diff in enumerate(DIFFICULTIES):
                for s, set_name in enumerate(SETS):
                    key = "%s/%s/%s/%s" % (cls, set_name, names[k], diff)
                    flat[key + "/r11"] = float(r11[c, d, s])
                    flat[key + "/r40"] = float(r40[c, d, s])
    pathlib.Path(args.out).write_text(json.dumps(flat, indent=1, sort_keys=True))
    print("port: %d numbers to %s" % (len(flat), args.out))


def cmd_devkit(args):
    plot = pathlib.Path(args.results) / "plot"
    flat = {}
    files = {"bbox": "_detection", "aos": "_orientation", "bev": "_detection_ground",
             "3d": "_detection_3d"}
    for cls in CLASSES:
        for metric, suffix in files.items():
            path = plot / (cls.lower() + suffix + ".txt")
            if not path.exists():
                continue
            rows = [[float(t) for t in l.split()] for l in path.read_text().splitlines() if l]
            for d, diff in enumerate(DIFFICULTIES):
                prec = [row[1 + d] for row in rows]
                key = "%s/official/%s/%s" % (cls, metric, diff)
                flat[key + "/r11"] = sum(prec[0::4]) / 11 * 100
                flat[key + "/r40"] = sum(prec[1:]) / 40 * 100
    pathlib.Path(args.out).write_text(json.dumps(flat, indent=1, sort_keys=True))
    print("devkit: %d numbers to %s" % (len(flat), args.out))


def cmd_ours(args):
    j = json.loads(pathlib.Path(args.json).read_text())
    flat = {}
    for cls, c in j["classes"].items():
        for set_name in SETS:
            for metric in ("bbox", "bev", "3d", "aos"):
                if metric not in c[set_name]:
                    continue
                m = c[set_name][metric]
                for d, diff in enumerate(DIFFICULTIES):
                    key = "%s/%s/%s/%s" % (cls, set_name, metric, diff)
                    flat[key + "/r11"] = m["ap_r11"][d]
                    flat[key + "/r40"] = m["ap_r40"][d]
    pathlib.Path(args.out).write_text(json.dumps(flat, indent=1, sort_keys=True))
    print("ours: %d numbers to %s" % (len(flat), args.out))


def cmd_compare(args):
    a = json.loads(pathlib.Path(args.a).read_text())
    b = json.loads(pathlib.Path(args.b).read_text())
    keys = sorted(set(a) & set(b))
    diffs = sorted(((abs(a[k] - b[k]), k) for k in keys), reverse=True)
    print("%d numbers in common (%d only in %s, %d only in %s)" %
          (len(keys), len(set(a) - set(b)), args.a, len(set(b) - set(a)), args.b))
    print("identical to 1e-4: %d; largest differences:" % sum(1 for d, _ in diffs if d <= 1e-4))
    for d, k in diffs[:args.top]:
        print("  %-40s %10.4f %10.4f  diff %.6f" % (k, a[k], b[k], d))
    by_metric = {}
    for d, k in diffs:
        m = k.split("/")[2]
        by_metric[m] = max(by_metric.get(m, 0.0), d)
    print("max difference per metric: " +
          ", ".join("%s %.6f" % (m, v) for m, v in sorted(by_metric.items())))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--out", required=True)
    m.add_argument("--frames", type=int, default=400)
    m.add_argument("--seed", type=int, default=1)
    m.add_argument("--real", help="use this label_2 folder as the ground truth")
    m.set_defaults(run=cmd_make)
    q = sub.add_parser("port")
    q.add_argument("--port", required=True, help="the kitti_object_eval_python folder")
    q.add_argument("--labels", required=True)
    q.add_argument("--detections", required=True)
    q.add_argument("--frames", required=True)
    q.add_argument("--out", required=True)
    q.set_defaults(run=cmd_port)
    k = sub.add_parser("devkit")
    k.add_argument("--results", required=True)
    k.add_argument("--out", required=True)
    k.set_defaults(run=cmd_devkit)
    o = sub.add_parser("ours")
    o.add_argument("--json", required=True)
    o.add_argument("--out", required=True)
    o.set_defaults(run=cmd_ours)
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--top", type=int, default=12)
    c.set_defaults(run=cmd_compare)
    args = p.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
