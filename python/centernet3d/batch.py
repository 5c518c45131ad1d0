"""Detection over a list or folder of point files on a Ray cluster (Ray Data).

Each input file becomes a row; ``map_batches`` sends batches of rows to a pool of actors, each
holding one detector (model and device chosen per actor) for its whole life; the driver writes
one result file per input, named like the input (``000123.bin`` -> ``000123.json`` or
``000123.txt`` for KITTI). A frame that fails (unreadable file, bad points, detector error) is
reported with its name and the rest are done. An actor that dies (its worker process or node
killed) is restarted by Ray and its batch retried, so every frame is written exactly once.

Workers read the inputs by path: on a multi-machine cluster the inputs (and the model, and the
calib folder for KITTI results) must be at the same path on every node (a shared filesystem);
the results come back to the driver, which alone writes the output folder.

    python -m centernet3d.batch --address auto --model car.safetensors \\
        --inputs velodyne_reduced/ --output results/ --workers 4 --device gpu --gpus-per-worker 1

``--address local`` (the default) starts a private single-machine Ray instance; ``auto`` joins
the cluster this machine is part of; ``HOST:PORT`` joins that head node.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import batch_backend
from .batch_backend import POINT_SUFFIXES, BackendError, read_points


def list_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Point files from files and folders (a folder's *.bin / *.npy, sorted by name).

    Raises ValueError for a missing path, an empty folder, or two inputs of the same name
    (their results would overwrite each other).
    """
    files: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix in POINT_SUFFIXES and p.is_file())
            if not found:
                raise ValueError(f"{item}: no .bin or .npy point files in this folder")
            files += found
        elif item.is_file():
            files.append(item)
        else:
            raise ValueError(f"{item}: no such file or folder")
    seen: dict[str, Path] = {}
    for path in files:
        if path.stem in seen:
            raise ValueError(f"{seen[path.stem]} and {path} have the same name: their results "
                             f"would overwrite each other")
        seen[path.stem] = path
    return [p.resolve() for p in files]


class DetectActor:
    """A Ray Data actor: one detector for its life; a batch of paths in, result texts out."""

    def __init__(self, backend, model, device, score_threshold, top_k, cli, fmt, calib,
                 image_size):
        self.detector = batch_backend.make_detector(backend, model, device, score_threshold,
                                                    top_k, cli)
        self.fmt, self.calib, self.image_size = fmt, calib, image_size

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        names, texts, errors, frames = [], [], [], []
        for path in batch["path"]:
            name = Path(path).stem
            try:
                frames.append((name, read_points(path)))
            except ValueError as err:
                names.append(name)
                texts.append("")
                errors.append(str(err))
        if frames:
            if self.fmt == "kitti":
                results = self.detector.kitti_many(frames, self.calib, self.image_size)
            else:
                results = self.detector.detect_many(frames)
            for (name, _), result in zip(frames, results):
                names.append(name)
                error = result.get("error") if isinstance(result, dict) else None
                texts.append("" if error else result if isinstance(result, str)
                             else json.dumps(result, indent=2) + "\n")
                errors.append(error or "")
        return {"name": np.array(names, dtype=object), "text": np.array(texts, dtype=object),
                "error": np.array(errors, dtype=object), "pid": np.full(len(names), os.getpid()),
                "node": np.array([_node_id()] * len(names), dtype=object)}


def _node_id() -> str:
    import ray
    try:
        return ray.get_runtime_context().get_node_id()
    except Exception:  # noqa: BLE001 - outside Ray (the single-process path)
        return ""


def run(inputs: Sequence[str | Path], output: str | Path, model: str | Path, *,
        address: str = "local", workers: int = 1, batch_size: int = 4, device: str | None = None,
        gpus_per_worker: float = 0, cpus_per_worker: float = 1, threads_per_worker: int | None = None,
        fmt: str = "json", calib: str | None = None, image_size: str | None = None,
        score_threshold: float | None = None, top_k: int | None = None, backend: str = "auto",
        cli: str | None = None, log=print) -> dict:
    """Runs the batch; returns {"frames", "written", "failed": {name: error}, "seconds", ...}.

    See the module's doc and ``python -m centernet3d.batch --help`` for the arguments.
    """
    import ray

    if fmt not in ("json", "kitti"):
        raise ValueError(f"format must be json or kitti, got {fmt!r}")
    if fmt == "kitti" and (calib is None or image_size is None):
        raise ValueError("KITTI results need a calib file or folder and an image size "
                         "(the 2D box is clipped to the image)")
    if workers < 1 or batch_size < 1:
        raise ValueError("workers and batch size must be at least 1")
    files = list_inputs(inputs)
    model = str(Path(model).resolve())
    if not Path(model).is_file():
        raise ValueError(f"model file {model}: no such file")
    calib = str(Path(calib).resolve()) if calib else None
    image_size = str(Path(image_size).resolve()) if image_size and Path(image_size).exists() \
        else image_size
    if backend == "cli":  # the driver resolves it once: a clear error before any actor starts
        cli = batch_backend.find_cli(cli)
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    suffix = ".txt" if fmt == "kitti" else ".json"

    # The actors import this package from where the driver did (an installed package's
    # site-packages, or a source tree on PYTHONPATH): the same path on every node.
    env = {"PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).absolute().parents[1]),
                                                        os.environ.get("PYTHONPATH")]))}
    if threads_per_worker:  # PoCL's CPU device: threads of each actor's detector
        env["POCL_MAX_PTHREAD_COUNT"] = str(threads_per_worker)
    for name in ("POCL_CACHE_DIR", "CN3D_DEVICE", "CN3D_CLI"):
        if name in os.environ:
            env[name] = os.environ[name]
    started = ray.is_initialized()
    if not started:
        ray.init(address=None if address == "local" else address,
                 runtime_env={"env_vars": env}, log_to_driver=False,
                 configure_logging=False, include_dashboard=False)
    start = time.monotonic()
    written, failed, pids, nodes = 0, {}, set(), set()
    try:
        context = ray.data.DataContext.get_current()
        context.enable_progress_bars = False
        context.execution_options.preserve_order = False
        items = [{"path": str(p)} for p in files]
        ds = ray.data.from_items(items, override_num_blocks=max(1, -(-len(items) // batch_size)))
        ds = ds.map_batches(
            DetectActor, batch_size=batch_size, batch_format="numpy",
            fn_constructor_kwargs=dict(backend=backend, model=model, device=device,
                                       score_threshold=score_threshold, top_k=top_k, cli=cli,
                                       fmt=fmt, calib=calib, image_size=image_size),
            compute=ray.data.ActorPoolStrategy(size=workers), num_cpus=cpus_per_worker,
            num_gpus=gpus_per_worker or None)
        seen: set[str] = set()
        for row in ds.iter_rows():
            name = row["name"]
            if name in seen:  # cannot happen with Ray's retries; refuse to hide it if it does
                raise RuntimeError(f"frame {name} came back twice")
            seen.add(name)
            pids.add(int(row["pid"]))
            nodes.add(row["node"])
            if row["error"]:
                failed[name] = row["error"]
                log(f"error: {name}: {row['error']}")
                continue
            tmp = out / f".{name}{suffix}.tmp"
            tmp.write_text(row["text"])
            tmp.replace(out / f"{name}{suffix}")
            written += 1
        missing = sorted({p.stem for p in files} - seen)
        for name in missing:
            failed[name] = "no result came back"
    finally:
        if not started:
            ray.shutdown()
    seconds = time.monotonic() - start
    return {"frames": len(files), "written": written, "failed": failed, "seconds": seconds,
            "frames_per_second": written / seconds if seconds else 0.0,
            "actor_processes": len(pids), "nodes": len(nodes)}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m centernet3d.batch",
        description="Detect objects in many point files on a Ray cluster; one result file per "
                    "input, with the input's name.")
    parser.add_argument("--inputs", nargs="+", required=True,
                        help="point files (.bin KITTI records or [N, 4] .npy) and folders of them")
    parser.add_argument("--output", required=True, help="folder for the result files")
    parser.add_argument("--model", required=True, help="model .safetensors file (same path on every node)")
    parser.add_argument("--address", default="local",
                        help="Ray cluster: local (a private one on this machine, the default), "
                             "auto (the cluster this machine belongs to), or HEAD_HOST:PORT")
    parser.add_argument("--workers", type=int, default=1, help="actors, each with one detector (default 1)")
    parser.add_argument("--batch-size", type=int, default=4, help="frames per actor call (default 4)")
    parser.add_argument("--device", help="device selector of each actor (see `centernet3d devices`)")
    parser.add_argument("--gpus-per-worker", type=float, default=0,
                        help="GPUs Ray reserves per actor (1: each actor gets its own GPU)")
    parser.add_argument("--cpus-per-worker", type=float, default=1, help="CPUs Ray reserves per actor")
    parser.add_argument("--threads-per-worker", type=int,
                        help="PoCL CPU threads per actor (POCL_MAX_PTHREAD_COUNT)")
    parser.add_argument("--format", choices=("json", "kitti"), default="json")
    parser.add_argument("--calib", help="KITTI calib file or folder of <frame>.txt (--format kitti)")
    parser.add_argument("--image-size", help="W,H or an image_sizes.txt file (--format kitti)")
    parser.add_argument("--threshold", type=float, help="score threshold (default: the model's)")
    parser.add_argument("--top-k", type=int, help="boxes kept per frame (default: the model's)")
    parser.add_argument("--backend", choices=batch_backend.BACKENDS, default="auto",
                        help="bindings (the compiled module), cli (the centernet3d executable), "
                             "or auto: bindings where they import")
    parser.add_argument("--cli", help="centernet3d executable for the cli backend")
    args = parser.parse_args(argv)
    try:
        summary = run(args.inputs, args.output, args.model, address=args.address,
                      workers=args.workers, batch_size=args.batch_size, device=args.device,
                      gpus_per_worker=args.gpus_per_worker, cpus_per_worker=args.cpus_per_worker,
                      threads_per_worker=args.threads_per_worker, fmt=args.format,
                      calib=args.calib, image_size=args.image_size, score_threshold=args.threshold,
                      top_k=args.top_k, backend=args.backend, cli=args.cli,
                      log=lambda line: print(line, file=sys.stderr))
    except (ValueError, BackendError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"frames: {summary['frames']}, written: {summary['written']}, failed: "
          f"{len(summary['failed'])}; {summary['seconds']:.1f} s, "
          f"{summary['frames_per_second']:.3f} frames/s on {summary['actor_processes']} actor "
          f"process(es), {summary['nodes']} node(s); results in {args.output}", file=sys.stderr)
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
