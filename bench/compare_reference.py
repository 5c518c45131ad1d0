#!/usr/bin/env python3
"""Side by side (issue 7): the runtime (`centernet3d detect`, PoCL) against the Python reference
(PyTorch CPU + spconv CPU) on the same model, frame and thread count, per stage and in total,
medians of several frames after warm-up, as ratios reference / runtime.

  <venv>/bin/python bench/compare_reference.py --centernet3d build/release/centernet3d \
      --model m.safetensors --points ../shared/data/kitti/training/velodyne_reduced/000000.bin \
      [--frames 5] [--warmup 1] [--threads 2] [--markdown out.md]

The runtime gets a folder holding --warmup + --frames links to the frame, so one process
runs them all; its per-frame JSON "timing_ms" is read from the --output folder. Its stage
names are mapped onto the reference's five (voxelize, sparse_encoder, backbone, heads, decode)
by STAGE_MAP; unknown names are listed as they are. POCL_MAX_PTHREAD_COUNT / CPU affinity set
the runtime's threads, torch.set_num_threads the reference's.
"""

import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
STAGES = ["voxelize", "sparse_encoder", "backbone", "heads", "decode"]
# runtime stage name -> reference stage
STAGE_MAP = {  # exactly Network::kStages (host/network/network.h)
    "voxelize": "voxelize", "voxel_features": "voxelize",
    "sparse_encoder": "sparse_encoder",
    "backbone": "backbone",
    "head": "heads",
    "decode": "decode",
}


def runtime_times(args, tmp):
    frames = os.path.join(tmp, "frames")
    outdir = os.path.join(tmp, "out")
    os.makedirs(frames)
    n = args.warmup + args.frames
    for i in range(n):
        os.symlink(os.path.abspath(args.points), os.path.join(frames, f"{i:06d}.bin"))
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT=str(args.threads))
    env.setdefault("POCL_CACHE_DIR", os.path.join(ROOT, "build", "pocl-cache"))
    subprocess.run([args.centernet3d, "detect", "--model", args.model, "--points", frames,
                    "--output", outdir, "--format", "json"], check=True, env=env)
    runs = []
    for f in sorted(glob.glob(os.path.join(outdir, "*.json")))[args.warmup:]:
        with open(f) as fh:
            d = json.load(fh)
        for frame in (d if isinstance(d, list) else [d]):
            runs.append(frame["timing_ms"])
    return runs


def reference_times(args):
    sys.path.insert(0, os.path.join(ROOT, "tools", "reference"))
    import torch
    import centernet3d_ref
    import network
    torch.set_num_threads(args.threads)
    tensors, cfg = centernet3d_ref.load_model(args.model)
    points = centernet3d_ref.read_points(args.points, cfg)
    net = network.Network(tensors, cfg)
    runs = []
    for _ in range(args.warmup + args.frames):
        runs.append(network.run(points, tensors, cfg, net)[2])
    return runs[args.warmup:]


def fold(runs):
    """Median per reference stage of the runtime's stage times (summed per frame)."""
    per = {}
    for r in runs:
        acc = {}
        for k, v in r.items():
            if k.lower() == "total" or k.endswith("_cpu"):
                continue
            acc[STAGE_MAP.get(k.lower(), k)] = acc.get(STAGE_MAP.get(k.lower(), k), 0.0) + v
        acc["total"] = r.get("total", sum(acc.values()))
        for k, v in acc.items():
            per.setdefault(k, []).append(v)
    return {k: statistics.median(v) for k, v in per.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--centernet3d", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--points", required=True)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--markdown")
    a = ap.parse_args(argv)
    ref = fold(reference_times(a))
    with tempfile.TemporaryDirectory() as tmp:
        rt = fold(runtime_times(a, tmp))
    rows = ["| stage | reference ms | runtime ms | reference / runtime |", "|---|---|---|---|"]
    for s in STAGES + sorted(k for k in rt if k not in STAGES + ["total"]) + ["total"]:
        r, t = ref.get(s), rt.get(s)
        ratio = f"{r / t:.2f}x" if r is not None and t else "-"
        rows.append(f"| {s} | {r:.1f} | {t:.1f} | {ratio} |".replace("None", "-")
                    if r is not None and t is not None else
                    f"| {s} | {'-' if r is None else f'{r:.1f}'} | {'-' if t is None else f'{t:.1f}'} | - |")
    text = "\n".join(rows)
    print(text)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(text + "\n")
    goal = ref["total"] / rt["total"] >= 1.5 and all(ref[s] > rt.get(s, float("inf")) for s in STAGES if s in rt)
    print(f"goal (>= 1.5x end to end, faster in every stage): {'met' if goal else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
