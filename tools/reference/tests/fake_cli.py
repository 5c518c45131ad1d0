#!/usr/bin/env python3
"""A stand-in for the runtime's `centernet3d` CLI built on the reference itself, to exercise the
plumbing of parity.py, make_golden.py and bench/compare_reference.py before the C++ executor
exists (their comparisons then trivially pass: it is a test of the scripts, not of the runtime).

  fake_cli.py random-model --config C --seed N --output M     (the reference's generator)
  fake_cli.py synth --seed N [--features 4|5] --output F.bin  (a small random scene)
  fake_cli.py detect --model M --points P|DIR [--dump D] [--output DIR] [--format json]
"""

import argparse
import glob
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import centernet3d_ref  # noqa: E402
import safetensors_np  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("random-model")
    r.add_argument("--config")
    r.add_argument("--seed", type=int)
    r.add_argument("--output")
    s = sub.add_parser("synth")
    s.add_argument("--seed", type=int)
    s.add_argument("--features", type=int, default=4)
    s.add_argument("--output")
    d = sub.add_parser("detect")
    d.add_argument("--model")
    d.add_argument("--points")
    d.add_argument("--dump")
    d.add_argument("--output")
    d.add_argument("--format", default="json")
    a = ap.parse_args()
    if a.cmd == "random-model":
        centernet3d_ref.main(["random-model", "--config", a.config, "--seed", str(a.seed), "--output", a.output])
    elif a.cmd == "synth":
        rng = np.random.default_rng(a.seed)
        pts = np.c_[rng.uniform(0, 30, (5000, 2)) * [1, 0.8] - [0, 12], rng.normal(-1.6, 0.3, 5000),
                    rng.uniform(0, 1, 5000)].astype("<f4")
        if a.features == 5:   # time lag 0, as `centernet3d synth --features 5`
            pts = np.c_[pts, np.zeros(len(pts), "<f4")].astype("<f4")
        pts.tofile(a.output)
    else:
        import torch
        import network
        torch.set_num_threads(2)
        tensors, cfg = centernet3d_ref.load_model(a.model)
        net = network.Network(tensors, cfg)
        files = sorted(glob.glob(os.path.join(a.points, "*.bin"))) if os.path.isdir(a.points) else [a.points]
        os.makedirs(a.output, exist_ok=True)
        for f in files:
            boxes, dump, tm = network.run(centernet3d_ref.read_points(f, cfg), tensors, cfg, net)
            for b in boxes:
                b.pop("cell")
            name = os.path.splitext(os.path.basename(f))[0]
            with open(os.path.join(a.output, name + ".json"), "w") as fh:
                json.dump({"frame": name, "boxes": boxes,
                           "timing_ms": {k: v for k, v in tm.items() if not k.endswith("_cpu")}}, fh)
            if a.dump:
                safetensors_np.write(a.dump, dump)


if __name__ == "__main__":
    main()
