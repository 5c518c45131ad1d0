#!/usr/bin/env python3
"""Trains CenterNet3D on the shared KITTI train frames (tools/train/split.json) and procedural
scenes, on the CPU. See docs/training.md.

  python3 tools/train/train.py --config models/kitti-car-small.json --out build/train/car \
      --iters 2500 [--synth-dir DIR --synth-share 0.5] [--threads 2]

Resumes from OUT/latest.pth when it exists (same config and schedule); --init starts a new
schedule from another run's weights (fine-tuning): a checkpoint, or a model file such as the
shipped models/kitti-car-small.safetensors. Writes OUT/log.csv (one
row per iteration), OUT/latest.pth every --checkpoint-every iterations and OUT/iter_N.pth every
--keep-every, all as mmdetection3d-style checkpoints: torch.save({"meta", "state_dict",
"optimizer"}) plus the scheduler and sampler state needed to resume exactly.
"""

import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _path  # noqa: F401,E402
import config as config_mod  # noqa: E402
import data  # noqa: E402
from augment import AugmentOptions  # noqa: E402
from losses import total_loss  # noqa: E402
from model import CenterNet3D  # noqa: E402
import safetensors_np  # noqa: E402  (tools/reference)

LOG_FIELDS = ["iter", "wall_s", "sec_per_iter", "lr", "loss", "center", "corner", "xy", "z", "dim",
              "dir", "corners3d", "voxels", "objects"]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="model config JSON (the runtime's schema)")
    p.add_argument("--out", required=True, help="folder for checkpoints and the log")
    p.add_argument("--iters", type=int, required=True, help="length of the one-cycle schedule")
    p.add_argument("--stop-at", type=int, default=None, help="stop (checkpointed) at this iteration")
    p.add_argument("--init", default=None,
                   help="start from these weights, a checkpoint (.pth) or a model file (.safetensors, "
                        "e.g. the shipped model); a new optimizer and schedule: fine-tuning")
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--lr", type=float, default=2.25e-4, help="base lr; the one-cycle peak is 10x")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--synth-dir", default=None, help="procedural scenes from `centernet3d synth`")
    p.add_argument("--synth-share", type=float, default=0.5, help="share of samples drawn from them")
    p.add_argument("--checkpoint-every", type=int, default=50)
    p.add_argument("--keep-every", type=int, default=500)
    p.add_argument("--reg-weight", type=float, default=1.0,
                   help="multiplies the box regression terms against the heatmaps' (fine-tuning "
                        "for box precision: balanced L1 pulls weakly on errors of a few cm)")
    p.add_argument("--corner3d-weight", type=float, default=0.0,
                   help="adds the 3D box-corner L1 loss (losses.box_corner_loss) with this weight; "
                        "0 (default) leaves it out, the code's losses")
    return p.parse_args(argv)


def initial_weights(path, cfg=None):
    """--init's state_dict: a checkpoint's, or a model file's tensors. tools/convert_checkpoint.py
    writes the state_dict's own tensors under their own names (num_batches_tracked included), so
    a model file holds exactly the weights it was made from and needs no checkpoint beside it.
    With cfg, a model file whose own config regresses the offsets through another activation
    (decode.xy_offset) is refused: its xy weights would start half a pixel off."""
    if path.endswith(".safetensors"):
        tensors, metadata = safetensors_np.read(path)
        if cfg is not None and config_mod.CONFIG_KEY in metadata:
            own = config_mod.parse(metadata[config_mod.CONFIG_KEY]).xy_offset
            if own != cfg.xy_offset:
                raise SystemExit(f"--init {path}: its offsets are decode.xy_offset {own!r}, the "
                                 f"config's {cfg.xy_offset!r} (v1-v11 were trained with 'unit')")
        return {name: torch.from_numpy(value) for name, value in tensors.items()}
    return torch.load(path)["state_dict"]


def make_model(cfg):
    return CenterNet3D(cfg, cfg.point_features, cfg.encoder_channels, cfg.backbone_channels,
                       cfg.head_channels)


def save_checkpoint(path, model, opt, sched, cfg, it, args, extra):
    tmp = path + ".tmp"
    torch.save({"meta": {"CLASSES": list(cfg.classes), "iter": it, "config": cfg.raw,
                         "seed": args.seed, "schedule_iters": args.iters, "torch": torch.__version__,
                         "reg_weight": args.reg_weight,
                         "corner3d_weight": args.corner3d_weight, **extra},
                "state_dict": model.state_dict(), "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict()}, tmp)
    os.replace(tmp, path)


def main(argv=None):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    with open(args.config) as f:
        cfg = config_mod.parse(f.read())
    os.makedirs(args.out, exist_ok=True)
    torch.manual_seed(args.seed)
    model = make_model(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, betas=(0.95, 0.99), weight_decay=0.01)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr * 10, total_steps=args.iters,
                                                pct_start=0.4, div_factor=10.0, final_div_factor=100.0,
                                                base_momentum=0.85, max_momentum=0.95)
    start = 0
    latest = os.path.join(args.out, "latest.pth")
    if args.init and not os.path.exists(latest):
        model.load_state_dict(initial_weights(args.init, cfg))
        print(f"weights from {args.init}", flush=True)
    if os.path.exists(latest):
        ck = torch.load(latest)
        if ck["meta"]["schedule_iters"] != args.iters:
            raise SystemExit(f"{latest}: schedule of {ck['meta']['schedule_iters']} iterations, "
                             f"not --iters {args.iters}")
        model.load_state_dict(ck["state_dict"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start = ck["meta"]["iter"]
        print(f"resumed from {latest} at iteration {start}", flush=True)

    real = data.kitti_scenes("train")
    synth = data.synth_scenes(args.synth_dir) if args.synth_dir else []
    db = data.build_database(real, cfg.classes)
    print(f"{len(real)} real train frames, {len(synth)} procedural scenes; database: "
          + ", ".join(f"{c} {db.count(c)}" for c in cfg.classes), flush=True)
    opts = AugmentOptions(sample_counts={c: (15 if c == "Car" else 6) for c in cfg.classes})
    maker = data.SampleMaker(cfg, db, opts)
    # Procedural scenes hold about 11 cars each already: no pasted ones there.
    synth_maker = data.SampleMaker(cfg, db, AugmentOptions(sample_counts={}))
    n_params = sum(p.numel() for p in model.parameters())
    print(f"model: {n_params / 1e6:.3f} M parameters; output map {data.output_hw(cfg)}", flush=True)

    log_path = os.path.join(args.out, "log.csv")
    new_log = not os.path.exists(log_path) or start == 0
    log = open(log_path, "w" if new_log else "a", newline="")
    writer = csv.DictWriter(log, fieldnames=LOG_FIELDS)
    if new_log:
        writer.writeheader()
    pixel = data.pixel_size(cfg)
    stop = min(args.stop_at or args.iters, args.iters)
    model.train()
    t0 = time.time()
    for it in range(start, stop):
        t_it = time.time()
        rng = np.random.default_rng([args.seed, it])
        samples = []
        for _ in range(args.batch):
            if synth and rng.random() < args.synth_share:
                samples.append(synth_maker(synth[rng.integers(len(synth))], rng))
            else:
                samples.append(maker(real[rng.integers(len(real))], rng))
        feats, taps, last, b, shape, targets = data.collate(samples, cfg.grid)
        heads = model(feats, taps, last, b, shape)
        loss, terms = total_loss(heads, targets, reg_weight=args.reg_weight,
                                 corner3d_weight=args.corner3d_weight, pixel_size=pixel)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        sched.step()
        dt = time.time() - t_it
        row = {"iter": it + 1, "wall_s": round(time.time() - t0, 2), "sec_per_iter": round(dt, 3),
               "lr": f"{opt.param_groups[0]['lr']:.3e}", "loss": f"{loss.item():.5f}",
               "voxels": feats.shape[0], "objects": int(targets["mask"].sum().item())}
        row.update({k: f"{v.item():.5f}" for k, v in terms.items()})
        writer.writerow(row)
        log.flush()
        if not math.isfinite(loss.item()):
            raise SystemExit(f"iteration {it + 1}: loss is {loss.item()}")
        if (it + 1) % 10 == 0:
            print(f"iter {it + 1}/{args.iters} loss {loss.item():.4f} "
                  + " ".join(f"{k} {v.item():.3f}" for k, v in terms.items())
                  + f" lr {opt.param_groups[0]['lr']:.2e} {dt:.2f} s/iter", flush=True)
        done = it + 1
        if done % args.checkpoint_every == 0 or done == stop:
            save_checkpoint(latest, model, opt, sched, cfg, done, args, {})
        if done % args.keep_every == 0 or done == args.iters:
            save_checkpoint(os.path.join(args.out, f"iter_{done}.pth"), model, opt, sched, cfg, done,
                            args, {})
    log.close()
    print(f"stopped at iteration {stop}", flush=True)


if __name__ == "__main__":
    main()
