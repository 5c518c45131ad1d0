"""Collects the heads' input around every labelled object, as the runtime computes it, for
refitting head branches on a frozen network (tools/train/head_refit.py).

For each scene it runs `centernet3d detect --dump` with the model, reads the backbone's output map
(the input of every head branch) and keeps, for each object of the config's classes, the window of
WINDOW x WINDOW pixels centred on the object's positive pixel (the pixel TargetMaker gives the
regression targets), with the object's box and the runtime's own regression outputs (xy, z, dim, dir) at that pixel
(head_refit.py checks that its copy of the branches reproduces them).

  tools/train/head_features.py --model models/kitti-car-small.safetensors \\
      --synth-dir build/train/synth9600 --synth-seeds 1:4001 --out build/refit/synth-1-4000.npz
  tools/train/head_features.py --model ... --split train --out build/refit/kitti-train.npz

Features come from the runtime rather than from tools/train/model.py because the runtime is what
the refit head will run on, and it is several times faster than a PyTorch forward on two cores.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _path  # noqa: F401,E402
import config as config_mod  # noqa: E402  (tools/reference)
from config import CONFIG_KEY  # noqa: E402
import safetensors_np  # noqa: E402  (tools/reference)
from data import kitti_scenes, synth_scene, target_maker  # noqa: E402
from evaluate import DEFAULT_CLI  # noqa: E402

WINDOW = 5
RUNTIME_OUTPUTS = ("xy", "z", "dim", "dir")   # 8 columns of the npz's "runtime"


def scene_windows(dump, boxes, targets):
    """(window, box, runtime outputs, positive pixel) of each box whose centre is on the map;
    targets: the model's TargetMaker, whose positive pixel carries the regression."""
    feat = dump["backbone"]
    C, H, W = feat.shape
    r = WINDOW // 2
    padded = np.zeros((C, H + 2 * r, W + 2 * r), np.float32)
    padded[:, r:r + H, r:r + W] = feat
    rows = []
    for box in boxes:
        cx, cy = targets.to_pixels(box[0], box[1])
        if not (0 <= cx < W and 0 <= cy < H):
            continue
        ci, cj = targets.positive_pixel(cx, cy)
        window = padded[:, cj:cj + WINDOW, ci:ci + WINDOW].copy()   # not a view: it would keep the map
        runtime = np.concatenate([dump[k][:, cj, ci] for k in RUNTIME_OUTPUTS])
        rows.append((window, box, runtime, (ci, cj)))
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="model file (.safetensors)")
    p.add_argument("--synth-dir", default=None, help="folder of `centernet3d synth` scenes (N.bin, N.txt, N_calib.txt)")
    p.add_argument("--synth-seeds", default=None, help="A:B, the scenes of seeds A..B-1 in --synth-dir")
    p.add_argument("--split", default=None, help="real KITTI frames of this split of tools/train/split.json")
    p.add_argument("--out", required=True, help="output .npz")
    p.add_argument("--cli", default=DEFAULT_CLI)
    args = p.parse_args(argv)
    if bool(args.synth_dir) == bool(args.split) or bool(args.synth_dir) != bool(args.synth_seeds):
        p.error("give either --synth-dir with --synth-seeds, or --split")
    _, metadata = safetensors_np.read(args.model)
    if CONFIG_KEY not in metadata:
        p.error(f"{args.model} has no model config in its metadata")
    cfg = config_mod.parse(metadata[CONFIG_KEY])
    if cfg.head != "split" or cfg.kswarp != "paper":
        # The positive pixel below is the paper form's (sub-pixel peaks), the branches the split head's.
        p.error(f"{args.model}: only split-head, paper-form models (this one: {cfg.head}, {cfg.kswarp})")
    targets = target_maker(cfg)
    if args.split:
        scenes = kitti_scenes(args.split)
        count = len(scenes)
    else:
        a, b = (int(v) for v in args.synth_seeds.split(":"))
        count = b - a
        # Read one at a time: thousands of scans do not fit in memory together.
        scenes = (synth_scene(args.synth_dir, str(s)) for s in range(a, b))
    windows, boxes, runtime, scene_ids, pixels = [], [], [], [], []
    start = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for k, scene in enumerate(scenes):
            pts = os.path.join(tmp, "points.bin")
            scene.points.astype("<f4").tofile(pts)
            dump_path = os.path.join(tmp, "dump.safetensors")
            run = subprocess.run([args.cli, "detect", "--model", args.model, "--points", pts, "--dump",
                                  dump_path], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if run.returncode:
                raise SystemExit(f"scene {scene.name}: centernet3d detect failed: {run.stderr.strip()}")
            dump, _ = safetensors_np.read(dump_path)
            keep = [i for i, n in enumerate(scene.names) if n in cfg.classes]
            for window, box, rt, pix in scene_windows(dump, scene.boxes[keep], targets):
                windows.append(window)
                boxes.append(box)
                runtime.append(rt)
                scene_ids.append(scene.name)
                pixels.append(pix)
            if (k + 1) % 50 == 0 or k + 1 == count:
                rate = (time.time() - start) / (k + 1)
                print(f"{k + 1}/{count} scenes, {len(boxes)} objects, {rate:.2f} s per scene, "
                      f"{rate * (count - k - 1) / 60:.1f} min left", flush=True)
    if not boxes:
        raise SystemExit(f"no object of {cfg.classes} in these scenes")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez(args.out, windows=np.stack(windows).astype(np.float32), boxes=np.array(boxes, np.float64),
             runtime=np.array(runtime, np.float32), scenes=np.array(scene_ids), pixels=np.array(pixels),
             model=os.path.abspath(args.model), model_sha256=safetensors_np.file_sha256(args.model))


if __name__ == "__main__":
    main()
