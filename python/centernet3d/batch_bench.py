"""Frames per second of centernet3d.batch with 1 and 2 workers on a two-node local Ray cluster.

    python -m centernet3d.batch_bench --model models/kitti-car-small.safetensors \\
        --inputs ../shared/data/kitti/training/velodyne_reduced --frames 16

Starts a head and one worker node on 127.0.0.1 (one CPU each, batch_cluster.LocalCluster),
runs the batch once per worker count (each actor with one PoCL thread), checks that every run
wrote the same results, and prints one JSON line per run with the load average before and after.
A warm-up run first fills the kernel cache, so the timed runs measure detection, not compiling.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from . import batch
from .batch_cluster import LocalCluster


def _results(folder: Path) -> dict:
    out = {}
    for path in sorted(folder.iterdir()):
        result = json.loads(path.read_text())
        result.pop("timing_ms", None)
        out[path.name] = result
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m centernet3d.batch_bench")
    parser.add_argument("--model", required=True)
    parser.add_argument("--inputs", required=True, help="folder of point files")
    parser.add_argument("--frames", type=int, default=16, help="the first N files of --inputs")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--batch-size", type=int, default=2)
    parser.add_argument("--backend", default="auto")
    args = parser.parse_args(argv)

    # A SIGTERM still stops the cluster (the with block's exit) instead of leaving it running.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    files = batch.list_inputs([args.inputs])[:args.frames]
    work = Path(tempfile.mkdtemp(prefix="cn3d-batch-bench-"))
    reference = None
    try:
        with LocalCluster(worker_nodes=1, cpus_per_node=1, timeout=180) as cluster:
            os.environ.update(cluster.env)
            runs = [("warm-up", max(args.workers), files[:max(args.workers) * args.batch_size])]
            runs += [(f"{w} worker(s)", w, files) for w in args.workers]
            for label, workers, inputs in runs:
                load_before = os.getloadavg()
                out = work / label.replace(" ", "-")
                summary = batch.run(inputs, out, args.model, address=cluster.address,
                                    workers=workers, batch_size=args.batch_size,
                                    threads_per_worker=1, backend=args.backend,
                                    log=lambda line: print(line, file=sys.stderr))
                if summary["failed"]:
                    print(f"{label}: failed frames {summary['failed']}", file=sys.stderr)
                    return 1
                if label != "warm-up":
                    results = _results(out)
                    if reference is not None and results != reference:
                        print(f"{label}: results differ from the first run", file=sys.stderr)
                        return 1
                    reference = results
                print(json.dumps({
                    "run": label, "frames": summary["written"],
                    "seconds": round(summary["seconds"], 2),
                    "frames_per_second": round(summary["frames_per_second"], 3),
                    "actor_processes": summary["actor_processes"], "nodes": summary["nodes"],
                    "load_before": [round(v, 2) for v in load_before],
                    "load_after": [round(v, 2) for v in os.getloadavg()]}), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
