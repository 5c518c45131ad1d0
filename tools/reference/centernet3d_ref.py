#!/usr/bin/env python3
"""Independent Python reference of the CenterNet3D network (PyTorch + spconv + torchvision).

  centernet3d_ref.py detect --model M.safetensors --points P.bin [--dump D.safetensors]
                            [--output boxes.json] [--threads 2] [--repeat N] [--warmup N]
  centernet3d_ref.py random-model --config C.json --seed N --output M.safetensors

`detect` prints (or writes) {"frame", "boxes": [...], "timing_ms": {...}} like
`centernet3d detect`, and with --dump writes every intermediate tensor of `centernet3d detect
--dump` as float32 in plain C,H,W (or N,C) order. See docs/reference.md.
Run it with the interpreter of the venv made by tools/reference/setup.sh.
"""

import argparse
import json
import os
import statistics
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import config as config_mod  # noqa: E402
import safetensors_np  # noqa: E402


def load_model(path):
    tensors, meta = safetensors_np.read(path)
    if config_mod.CONFIG_KEY not in meta:
        raise SystemExit(f"{path}: no __metadata__[{config_mod.CONFIG_KEY!r}]")
    return tensors, config_mod.parse(meta[config_mod.CONFIG_KEY])


def read_points(path, cfg):
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % cfg.point_features:
        raise SystemExit(f"{path}: {raw.size * 4} bytes is not a multiple of "
                         f"{cfg.point_features} float32 per point")
    pts = raw.reshape(-1, cfg.point_features).astype(np.float32)
    return pts[np.all(np.isfinite(pts), axis=1)]


def sgemm_gflops(n=2048, reps=5):
    """torch.mm float32 GFLOP/s at the current thread count (best of reps): the same-run ceiling."""
    import time
    import torch
    a = torch.randn(n, n)
    b = torch.randn(n, n)
    torch.mm(a, b)
    best = min(_timed(lambda: torch.mm(a, b), time) for _ in range(reps))
    return 2.0 * n ** 3 / best / 1e9


def _timed(f, time):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def cmd_detect(args):
    import torch
    import network
    torch.set_num_threads(args.threads)
    tensors, cfg = load_model(args.model)
    points = read_points(args.points, cfg)
    net = network.Network(tensors, cfg)
    sgemm = sgemm_gflops() if args.sgemm else None
    runs = []
    for _ in range(args.warmup + args.repeat):
        boxes, dump, tm = network.run(points, tensors, cfg, net)
        runs.append(tm)
    runs = runs[args.warmup:]
    timing = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    if not args.cells:
        for b in boxes:
            b.pop("cell", None)
    result = {"frame": os.path.splitext(os.path.basename(args.points))[0], "boxes": boxes,
              "timing_ms": timing}
    if args.repeat > 1:
        result["timing_runs_ms"] = runs
    if sgemm is not None:
        result["sgemm_gflops"] = sgemm
    result["counts"] = {"points": int(points.shape[0]), "voxels": int(dump["voxel_features"].shape[0])}
    text = json.dumps(result, indent=1)
    if args.output:
        with open(args.output, "w") as f:
            f.write(text + "\n")
    else:
        print(text)
    if args.dump:
        safetensors_np.write(args.dump, dump, {"centernet3d.dump": "reference"})
    print(f"reference: {len(boxes)} boxes, {result['counts']['voxels']} voxels; wall (cpu) ms: "
          + ", ".join(f"{k} {v:.1f} ({timing[k + '_cpu']:.1f})" for k, v in timing.items()
                      if not k.endswith("_cpu")), file=sys.stderr)


def cmd_random_model(args):
    import random_model
    with open(args.config) as f:
        text = f.read()
    random_model.write(args.output, text, args.seed, velocity=True if args.velocity else None)
    print(f"wrote {args.output}", file=sys.stderr)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("detect")
    d.add_argument("--model", required=True)
    d.add_argument("--points", required=True)
    d.add_argument("--dump")
    d.add_argument("--output")
    d.add_argument("--threads", type=int, default=2)
    d.add_argument("--repeat", type=int, default=1)
    d.add_argument("--warmup", type=int, default=0)
    d.add_argument("--sgemm", action="store_true",
                   help="also measure torch.mm SGEMM GFLOP/s at --threads (reported as sgemm_gflops)")
    d.add_argument("--cells", action="store_true",
                   help="add each box's map cell {class,row,col} (for parity checks)")
    d.set_defaults(func=cmd_detect)
    r = sub.add_parser("random-model")
    r.add_argument("--config", required=True)
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--output", required=True)
    r.add_argument("--velocity", action="store_true", help="add the velocity output even if the config has none")
    r.set_defaults(func=cmd_random_model)
    args = ap.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
