#!/usr/bin/env python3
"""Golden files for the runtime's CI parity test (issue 7), made by the reference.

  make_golden.py --centernet3d build/release/centernet3d --config models/tiny-test.json \
                 --model-seed 7 --synth-seed 3 --output tests/data/reference/tiny-test-s3.json

The model is `centernet3d random-model --config C --seed MODEL_SEED`, or with --model a model
file of the repository (the shipped trained model: its real boxes, which a random model's scores
rarely give), and the frame `centernet3d synth --seed SYNTH_SEED` (or --points FILE), so the
golden file holds no weights or points: the ctest regenerates both (or checks the model file's
sha256), runs `centernet3d detect --dump`, and checks the sampled values. The file is JSON:

  {"config": path, "model_seed" | "model": path, "model_sha256",
   "synth_seed" (+ "point_features") | "points", "points_count", "voxels",
   "boxes": [detect boxes + "cell": {class, row, col}],
   "tensors": {name: {"shape": [...], "max_abs": float, "index": [flat C-order indices],
                      "value": [float32 values]}}}

Tolerance for the test: |runtime - value| <= 1e-4 * max_abs per tensor; boxes as compare.py.
Positions are seeded-random (`--positions` per tensor, spread over all tensors ~ a few thousand);
the confidence positions avoid the pixels compare.py excuses (it explains why): for a code-form
KSWarp model those whose corner lies within 1e-3 px of an integer, for a paper-form one those
flagged ill-conditioned (compare.ill_conditioned_pixels).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare  # noqa: E402
import config as config_mod  # noqa: E402
import safetensors_np  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--centernet3d", required=True, help="the runtime's CLI binary")
    ap.add_argument("--config", help="model config of a random model (with --model-seed)")
    ap.add_argument("--model-seed", type=int, default=1)
    ap.add_argument("--model", help="a model file of the repository instead of a random model, "
                                    "by its path from the repository root")
    ap.add_argument("--synth-seed", type=int)
    ap.add_argument("--points")
    ap.add_argument("--positions", type=int, default=300)
    ap.add_argument("--output", required=True)
    a = ap.parse_args(argv)
    import torch
    import network
    torch.set_num_threads(2)
    if bool(a.config) == bool(a.model):
        ap.error("give --config (a random model of --model-seed) or --model")
    with tempfile.TemporaryDirectory() as tmp:
        model = a.model
        if not model:
            model = os.path.join(tmp, "model.safetensors")
            subprocess.run([a.centernet3d, "random-model", "--config", a.config, "--seed",
                            str(a.model_seed), "--output", model], check=True)
        tensors, meta = safetensors_np.read(model)
        cfg = config_mod.parse(meta[config_mod.CONFIG_KEY])
        points = a.points
        if points is None:
            if a.synth_seed is None:
                raise SystemExit("give --synth-seed or --points")
            points = os.path.join(tmp, "frame.bin")
            subprocess.run([a.centernet3d, "synth", "--seed", str(a.synth_seed), "--features",
                            str(cfg.point_features), "--output", points], check=True)
        pts = np.fromfile(points, dtype="<f4").reshape(-1, cfg.point_features)
        boxes, dump, _ = network.run(pts, tensors, cfg)
    rng = np.random.default_rng((0 if a.model else a.model_seed) * 1000 + (a.synth_seed or 0))
    out = {"config": a.config, "model_seed": a.model_seed} if not a.model else \
        {"model": a.model, "model_sha256": safetensors_np.file_sha256(a.model)}
    out.update({"points_count": int(pts.shape[0]), "voxels": int(dump["voxel_features"].shape[0]),
                "boxes": boxes, "tensors": {}})
    if a.synth_seed is not None and a.points is None:
        out["synth_seed"] = a.synth_seed
        out["point_features"] = cfg.point_features   # synth --features
    else:
        out["points"] = a.points
    near = None   # confidence pixels compare.py would excuse: not sampled
    R = cfg.grid[2] // dump["confidence"].shape[2]
    if cfg.kswarp == "code":
        near = compare.near_integer_pixels(dump, cfg, R)
    elif cfg.kswarp == "paper":
        near = compare.ill_conditioned_pixels(dump, cfg, R)
    for name, arr in dump.items():
        flat = arr.reshape(-1)
        n = min(a.positions, flat.size)
        idx = np.sort(rng.choice(flat.size, size=n, replace=False)) if n else np.zeros(0, np.int64)
        if name == "confidence" and near is not None:
            hw = arr.shape[1] * arr.shape[2]
            idx = idx[~near.reshape(-1)[idx % hw]]
        out["tensors"][name] = {"shape": list(arr.shape), "max_abs": float(np.abs(arr).max()) if arr.size else 0.0,
                                "index": idx.tolist(), "value": [float(v) for v in flat[idx]]}
    os.makedirs(os.path.dirname(os.path.abspath(a.output)), exist_ok=True)
    with open(a.output, "w") as f:
        json.dump(out, f, separators=(",", ":"))
    print(f"wrote {a.output}: {len(boxes)} boxes, "
          f"{sum(len(t['index']) for t in out['tensors'].values())} sampled values", file=sys.stderr)


if __name__ == "__main__":
    main()
