#!/usr/bin/env python3
"""The full parity run of issue 7 in one command (needs the reference venv and the runtime CLI).

  <venv>/bin/python tools/reference/parity.py --centernet3d build/release/centernet3d \
      [--configs models/*.json] [--models M.safetensors ...] [--seed 1] [--synth-seeds 1 2]
      [--markdown docs/reference-parity.md]

For every config: a random-weight model (`centernet3d random-model --seed`), then every real
reduced KITTI frame (../shared/data/kitti/training/velodyne_reduced/*.bin) and the synthetic
scenes (`centernet3d synth --seed S --features F`, F the config's point features; a
5-feature config such as nuScenes runs on the synthetic scenes only) through both `centernet3d detect --dump` and the
reference; compare.py's checks on each; the worst ratio per tensor per config is reported.
"""

import argparse
import glob
import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import compare  # noqa: E402
import config as config_mod  # noqa: E402
import safetensors_np  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--centernet3d", required=True)
    ap.add_argument("--configs", nargs="+", default=sorted(
        p for p in glob.glob(os.path.join(ROOT, "models", "*.json")) if not p.endswith(".accuracy.json")))
    ap.add_argument("--models", nargs="*", default=[],
                    help="model files (e.g. the trained models/kitti-car-small.safetensors) run as they are, "
                         "after the random-weight model of each --configs entry")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--synth-seeds", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--frames", default=os.path.join(ROOT, "..", "shared", "data", "kitti", "training",
                                                     "velodyne_reduced"))
    ap.add_argument("--markdown")
    a = ap.parse_args(argv)
    import numpy as np
    import torch
    import network
    torch.set_num_threads(2)
    cli = a.centernet3d
    lines = ["| config | frame | worst tensor ratio outside excused pixels (tensor) | excused confidence "
             "pixels (share) | flagged share | KSWarp on runtime heads | boxes | pass |",
             "|---|---|---|---|---|---|---|---|"]
    worst_per = {}      # (config, tensor) -> [worst ratio over all values, outside excused pixels]
    excused = {}        # config -> [excused pixels, pixels of all maps, worst flagged share, worst residual]
    ok_all = True
    with tempfile.TemporaryDirectory() as tmp:
        runs = [(c, None) for c in a.configs] + [(None, m) for m in a.models]
        for cfg_path, model in runs:
            if model is None:
                cname = os.path.splitext(os.path.basename(cfg_path))[0]
                model = os.path.join(tmp, cname + ".safetensors")
                subprocess.run([cli, "random-model", "--config", cfg_path, "--seed", str(a.seed),
                                "--output", model], check=True)
            else:
                cname = os.path.basename(model)
            tensors, meta = safetensors_np.read(model)
            cfg = config_mod.parse(meta[config_mod.CONFIG_KEY])
            net = network.Network(tensors, cfg)
            inputs = sorted(glob.glob(os.path.join(a.frames, "*.bin"))) if cfg.point_features == 4 else []
            for s in a.synth_seeds:
                p = os.path.join(tmp, f"synth{s}.bin")
                subprocess.run([cli, "synth", "--seed", str(s), "--features", str(cfg.point_features),
                                "--output", p], check=True)
                inputs.append(p)
            for pts_path in inputs:
                frame = os.path.splitext(os.path.basename(pts_path))[0]
                pts = np.fromfile(pts_path, dtype="<f4").reshape(-1, cfg.point_features)
                boxes, ref, _ = network.run(pts, tensors, cfg, net)
                dump = os.path.join(tmp, "dump.safetensors")
                outdir = tempfile.mkdtemp(dir=tmp)   # fresh per run: exactly this frame's JSON
                subprocess.run([cli, "detect", "--model", model, "--points", pts_path, "--dump", dump,
                                "--output", outdir, "--format", "json"], check=True)
                got, _ = safetensors_np.read(dump)
                (out_json,) = glob.glob(os.path.join(outdir, "*.json"))
                with open(out_json) as f:
                    gb = json.load(f)
                gb = gb["boxes"] if isinstance(gb, dict) else gb[0]["boxes"]
                ok_t, rows = compare.compare_tensors(ref, got, cfg)
                R = cfg.grid[2] // ref["confidence"].shape[2]
                ok_b, binfo = compare.compare_boxes(boxes, gb, cfg, R, ref["confidence"])
                outside = lambda r: r.get("ratio_outside_excused", r["ratio"])  # noqa: E731
                worst = max((r for r in rows if "ratio" in r), key=outside)
                for r in rows:
                    if "ratio" in r:
                        w = worst_per.setdefault((cname, r["tensor"]), [0.0, 0.0])
                        w[0] = max(w[0], r["ratio"])
                        w[1] = max(w[1], outside(r))
                conf = next((r for r in rows if "excused_pixels" in r), None)
                bpx, flag, resid = "-", "-", "-"
                if conf is not None:
                    e = excused.setdefault(cname, [0, 0, None, 0.0])
                    e[0] += conf["excused_pixels"]
                    e[1] += int(np.prod(ref["confidence"].shape[1:]))   # pixels of the map
                    e[3] = max(e[3], conf["ratio_kswarp_on_runtime_heads"])
                    bpx = f"{conf['excused_pixels']} ({conf['excused_share']:.1e})"
                    resid = f"{conf['ratio_kswarp_on_runtime_heads']:.1e}"
                    if "flagged_share" in conf:
                        e[2] = max(e[2] or 0.0, conf["flagged_share"])
                        flag = f"{conf['flagged_share']:.1e}"
                ok = ok_t and ok_b
                ok_all &= ok
                lines.append(f"| {cname} | {frame} | {outside(worst):.2e} ({worst['tensor']}) | {bpx} | {flag} | "
                             f"{resid} | {binfo['count']}{' (%d tied, %.1e apart)' % (binfo['tied'], binfo['worst']['tie_gap']) if binfo['tied'] else ''}"
                             f"{'' if ok_b else ' ' + '; '.join(binfo['problems'][:3])} | {'yes' if ok else 'NO'} |")
                failing = [f"{r['tensor']}: ratio {r.get('ratio', math.nan):.2e}, "
                           f"{r.get('other_mismatched_pixels', '-')} mismatched pixels not excused"
                           for r in rows if not r.get("pass")]
                if failing:
                    print("  FAIL " + "; ".join(failing), flush=True)
                print(lines[-1], flush=True)
    lines += ["", "Worst ratio max|diff| / max|reference| per tensor over all frames (and outside the "
              "excused confidence pixels):", "",
              "| config | tensor | worst ratio | outside excused pixels |", "|---|---|---|---|"]
    lines += [f"| {c} | {t} | {v[0]:.2e} | {v[1]:.2e} |" for (c, t), v in sorted(worst_per.items())]
    lines += ["", "Excused confidence pixels per config (all frames together), the largest share of the "
              "map flagged ill-conditioned on one frame (paper form), and the worst ratio of the "
              "reference's KSWarp on the runtime's heads against the runtime's confidence:", "",
              "| config | excused pixels | of map pixels | share | largest flagged share | KSWarp on runtime heads |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {c} | {e[0]} | {e[1]} | {e[0] / max(e[1], 1):.1e} | "
              f"{'-' if e[2] is None else f'{e[2]:.1e}'} | {e[3]:.1e} |"
              for c, e in sorted(excused.items())]
    text = "\n".join(lines)
    print(text)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write("# Parity with the reference (tools/reference/parity.py)\n\n" + text + "\n")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
