#!/usr/bin/env python3
"""Draws the loss curves of a training log (train.py's log.csv) as a PNG.

  python3 tools/train/plot_losses.py build/train/car/log.csv docs/images/training-loss.png
"""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TERMS = ["loss", "center", "corner", "xy", "z", "dim", "dir", "corners3d"]   # the last is optional


def smooth(y, n=25):
    if len(y) < n:
        return np.asarray(y)
    k = np.ones(n) / n
    return np.convolve(np.pad(y, (n // 2, n - 1 - n // 2), mode="edge"), k, mode="valid")


def main(argv=None):
    argv = argv or sys.argv[1:]
    if len(argv) != 2:
        raise SystemExit("usage: plot_losses.py LOG.csv OUT.png")
    rows = list(csv.DictReader(open(argv[0])))
    if not rows:
        raise SystemExit(f"{argv[0]}: no iterations logged")
    it = np.array([int(r["iter"]) for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for t in (t for t in TERMS if rows[0].get(t)):
        y = np.array([float(r[t]) for r in rows])
        axes[0].plot(it, smooth(y), label=t, linewidth=1.8 if t == "loss" else 1.0)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("iteration")
    axes[0].set_ylabel("loss (moving average of 25)")
    axes[0].legend(ncol=2, fontsize=8)
    axes[0].grid(alpha=0.3)
    axes[1].plot(it, [float(r["lr"]) for r in rows], color="tab:gray")
    axes[1].set_xlabel("iteration")
    axes[1].set_ylabel("learning rate")
    axes[1].grid(alpha=0.3)
    fig.suptitle(f"{argv[0]}: {len(rows)} iterations, {float(rows[-1]['wall_s']) / 3600:.2f} h")
    fig.tight_layout()
    fig.savefig(argv[1], dpi=90)


if __name__ == "__main__":
    main()
