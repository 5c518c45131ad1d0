#!/usr/bin/env python3
"""Side by side (issue 16): the dense part of the detector (2D backbone + heads: everything after
the BEV map, up to the head outputs) in this runtime, ONNX Runtime CPU and OpenVINO CPU, on the
same model, shapes and machine, in one run.

  build/engines-venv/bin/python bench/compare_engines.py \
      --centernet3d build/release/host/centernet3d \
      (--model models/kitti-car-small.safetensors | --config models/kitti-car-code.json [--seed 0]) \
      --points ../shared/data/kitti/training/velodyne_reduced/000000.bin \
      [--runs 10] [--warmup 2] [--threads N] [--sgemm-ceiling build/release/bench/sgemm_ceiling] \
      [--markdown out.md] [--onnx keep.onnx]

(bench/engines_setup.sh makes the venv.) What runs, in this order:
  1. the same-run ceilings: `sgemm_ceiling` (Eigen SGEMM and FMA peak at --threads);
  2. the runtime: `centernet3d detect --dump` once, for the frame's BEV map (the engines' input),
     then `centernet3d bench` (--warmup + --runs frames); its dense part per frame is the sum of
     the medians of its "backbone" and "head" stages (best: the sum of their minima);
  3. the ONNX model: the dense part built in PyTorch from tools/reference/network.py's own
     backbone and heads, with the model file's weights, exported by torch.onnx.export. DCNv2 has
     no ONNX op, so there it is a plain 3x3 conv of the same channels, weights and bias (the
     offset/mask conv before it is kept, as an extra output so no engine prunes it): the engines
     skip DCNv2's bilinear sampling, so their job is slightly cheaper than the runtime's;
  4. ONNX Runtime (CPUExecutionProvider) and OpenVINO ("CPU"), each with its default settings and
     with its thread count set to --threads, and OpenVINO once more with f32 inference precision
     where its default precision is not f32 (it picks bf16 on CPUs with AMX / AVX-512 BF16);
     every output is checked against PyTorch's;
  5. the ceilings once more.
All times are wall clock; each engine's figure is the median of --runs after --warmup.
FLOPs: 2 x multiply-adds of every conv of the dense part, counted from the actual input, weight
and output shapes of one PyTorch forward (conv: 2 * out.numel() * Cin/groups * kh * kw;
transposed conv: 2 * in.numel() * Cout * kh * kw), DCNv2 counted as its 3x3 conv; bias, BatchNorm
and activations are not counted. The same count is used for every engine (Winograd and the like
are credited at the direct-convolution work).
"""

import argparse
import contextlib
import json
import warnings
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from unittest import mock

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tools", "reference"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

import centernet3d_ref  # noqa: E402
import network  # noqa: E402
import safetensors_np  # noqa: E402

DCN_EXTRA_OUTPUT = "dcn_offset_mask"


class DenseNetwork(network.Network):
    """network.Network's backbone and heads, without its sparse encoder (so without spconv), and
    with DCNv2 replaced by a plain 3x3 conv (no ONNX op exists for it)."""

    def __init__(self, tensors, cfg):  # pylint: disable=super-init-not-called
        self.t = tensors
        self.cfg = cfg
        specs = network.MERGE_HEADS if cfg.head == "merge" else network.SPLIT_HEADS
        self.head_specs = specs + [h for h in network.OPTIONAL_HEADS
                                   if f"bbox_head.{h[0]}.0.weight" in tensors]
        self.w = {k: network._t(v) for k, v in tensors.items() if v.dtype != np.int64}
        self.offset_mask = None

    def dcnv2(self, x, om, weight, bias):  # pylint: disable=arguments-differ
        self.offset_mask = om
        return F.conv2d(x, weight, bias, padding=1)


class DenseModule(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net
        self.names = [name for _, name, _ in net.head_specs] + [DCN_EXTRA_OUTPUT]

    def forward(self, bev):
        heads = self.net.heads(self.net.backbone(bev))
        return tuple(heads[n] for n in self.names[:-1]) + (self.net.offset_mask,)


@contextlib.contextmanager
def count_flops():
    """Counts 2 x multiply-adds of F.conv2d / F.conv_transpose2d calls made inside."""
    total = {"flops": 0, "convs": 0}
    conv2d, deconv = F.conv2d, F.conv_transpose2d

    def conv_counted(x, w, *a, **k):
        y = conv2d(x, w, *a, **k)
        total["flops"] += 2 * y.numel() * w.shape[1] * w.shape[2] * w.shape[3]
        total["convs"] += 1
        return y

    def deconv_counted(x, w, *a, **k):
        y = deconv(x, w, *a, **k)
        total["flops"] += 2 * x.numel() * w.shape[1] * w.shape[2] * w.shape[3]
        total["convs"] += 1
        return y

    with mock.patch.object(F, "conv2d", conv_counted), \
            mock.patch.object(F, "conv_transpose2d", deconv_counted):
        yield total


def median_ms(fn, runs, warmup):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), min(times)


def ceilings(path, threads):
    """{'eigen_sgemm_gflops': x, 'fma_peak_gflops': y} as printed by bench/sgemm_ceiling."""
    if not path or not os.access(path, os.X_OK):
        print(f"no SGEMM ceiling: {path or '(none given)'} is not an executable", file=sys.stderr)
        return {}
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT=str(threads), OMP_NUM_THREADS=str(threads))
    out = subprocess.run([path], check=True, capture_output=True, text=True, env=env).stdout
    return {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\w+_gflops) ([\d.]+)", out, re.M)}


def runtime_env(args):
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT=str(args.threads))
    env.setdefault("POCL_CACHE_DIR", os.path.join(ROOT, "build", "pocl-cache"))
    return env


def runtime_bev(args, tmp):
    """The frame's BEV map [1, C, H, W] from `centernet3d detect --dump`."""
    dump = os.path.join(tmp, "dump.safetensors")
    subprocess.run([args.centernet3d, "detect", "--model", args.model, "--points", args.points,
                    "--dump", dump, "--output", os.path.join(tmp, "out")],
                   check=True, env=runtime_env(args), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return safetensors_np.read(dump)[0]["bev"][None]


def runtime_dense_ms(args):
    """`centernet3d bench`: (backbone + head median ms, the same of the minima, per-stage
    medians, device line)."""
    out = subprocess.run([args.centernet3d, "bench", "--model", args.model, "--points", args.points,
                          "--frames", str(args.runs), "--warmup", str(args.warmup)],
                         check=True, capture_output=True, text=True, env=runtime_env(args)).stdout
    rows = {m.group(1): (float(m.group(2)), float(m.group(3)))
            for m in re.finditer(r"^(\w+)\s+([\d.]+)\s+([\d.]+)\s+[\d.]+\s*$", out, re.M)}
    stages = {k: v[0] for k, v in rows.items()}
    device = next((line.split(":", 1)[1].strip() for line in out.splitlines()
                   if line.startswith("device:")), "?")
    if "backbone" not in stages or "head" not in stages:
        raise SystemExit(f"centernet3d bench printed no backbone/head rows:\n{out}")
    best = rows["backbone"][1] + rows["head"][1]
    return stages["backbone"] + stages["head"], best, stages, device


def worst_error(got, want):
    """Worst over the outputs of max |got - want| / max |want|."""
    return max(float(np.abs(g - w).max() / max(float(np.abs(w).max()), 1e-30))
               for g, w in zip(got, want))


def time_ort(path, x, want, threads, args):
    import onnxruntime as ort
    so = ort.SessionOptions()
    if threads:
        so.intra_op_num_threads = threads
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feed = {sess.get_inputs()[0].name: x}
    err = worst_error(sess.run(None, feed), want)
    ms, best = median_ms(lambda: sess.run(None, feed), args.runs, args.warmup)
    return ms, best, err, "f32"


def time_openvino(path, x, want, config, args):
    import openvino as ov
    compiled = ov.Core().compile_model(path, "CPU", config)
    req = compiled.create_infer_request()
    res = req.infer({0: x})
    err = worst_error([res[o] for o in compiled.outputs], want)
    ms, best = median_ms(lambda: req.infer({0: x}), args.runs, args.warmup)
    precision = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()  # f32, bf16, f16
    threads = int(compiled.get_property("INFERENCE_NUM_THREADS"))
    return ms, best, err, f"{precision}, {threads} threads"


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(line.split(":", 1)[1].strip() for line in out.splitlines()
                    if line.startswith("Model name"))
    except (OSError, StopIteration):
        return platform.processor() or "?"


def default_threads():
    env = os.environ.get("POCL_MAX_PTHREAD_COUNT")
    return int(env) if env else len(os.sched_getaffinity(0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--centernet3d", required=True)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", help="model .safetensors file")
    src.add_argument("--config", help="model config JSON: a model with random weights "
                                      "(`centernet3d random-model`, --seed) is made and used")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--points", required=True)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=default_threads(),
                    help="PoCL's thread count, set for the engines too (default: "
                         "$POCL_MAX_PTHREAD_COUNT or all cores)")
    ap.add_argument("--sgemm-ceiling", default=os.path.join(ROOT, "build", "release", "bench", "sgemm_ceiling"))
    ap.add_argument("--markdown")
    ap.add_argument("--onnx", help="keep the exported ONNX model here")
    a = ap.parse_args(argv)
    # network._t wraps the model file's read-only arrays; torch warns once per tensor.
    warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
    import onnxruntime as ort
    import openvino as ov

    load = [os.getloadavg()]
    ceil = [ceilings(a.sgemm_ceiling, a.threads)]
    torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory() as tmp:
        if a.config:
            a.model = os.path.join(tmp, "model.safetensors")
            subprocess.run([a.centernet3d, "random-model", "--config", a.config, "--seed",
                            str(a.seed), "--output", a.model], check=True, stdout=subprocess.DEVNULL)
        tensors, cfg = centernet3d_ref.load_model(a.model)
        x = np.ascontiguousarray(runtime_bev(a, tmp), dtype=np.float32)
        rt_ms, rt_best, rt_stages, device = runtime_dense_ms(a)
        module = DenseModule(DenseNetwork(tensors, cfg)).eval()
        xt = torch.from_numpy(x)
        with torch.no_grad(), count_flops() as fl:
            want = [t.numpy() for t in module(xt)]
        onnx_path = a.onnx or os.path.join(tmp, "dense.onnx")
        with torch.no_grad():
            torch.onnx.export(module, xt, onnx_path, input_names=["bev"], output_names=module.names,
                              opset_version=13)
        rows = [("this runtime (PoCL)", f"{a.threads} threads (POCL_MAX_PTHREAD_COUNT)", "f32",
                 rt_ms, rt_best, None)]
        for label, threads in (("default", 0), (f"intra_op_num_threads={a.threads}", a.threads)):
            ms, best, err, prec = time_ort(onnx_path, x, want, threads, a)
            rows.append((f"ONNX Runtime {ort.__version__}", label, prec, ms, best, err))
        ov_configs = [("default", {}), (f"INFERENCE_NUM_THREADS={a.threads}", {"INFERENCE_NUM_THREADS": a.threads})]
        ov_default_prec = None
        for label, conf in ov_configs:
            ms, best, err, prec = time_openvino(onnx_path, x, want, conf, a)
            ov_default_prec = ov_default_prec or prec.split(",")[0]
            rows.append((f"OpenVINO {ov.__version__.split('-')[0]}", label, prec, ms, best, err))
        if ov_default_prec != "f32":
            conf = {"INFERENCE_NUM_THREADS": a.threads, "INFERENCE_PRECISION_HINT": "f32"}
            ms, best, err, prec = time_openvino(onnx_path, x, want, conf, a)
            rows.append((f"OpenVINO {ov.__version__.split('-')[0]}",
                         f"INFERENCE_NUM_THREADS={a.threads}, INFERENCE_PRECISION_HINT=f32",
                         prec, ms, best, err))
    ceil.append(ceilings(a.sgemm_ceiling, a.threads))
    load.append(os.getloadavg())

    gflop = fl["flops"] / 1e9
    sgemm = [c.get("eigen_sgemm_gflops") for c in ceil]
    fma = [c.get("fma_peak_gflops") for c in ceil]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    lines = [
        f"machine: {cpu_model()}, {os.cpu_count()} CPUs; runtime device: {device}",
        f"model: {a.config or a.model} ({cfg.raw.get('name', '?')}"
        f"{f', random weights, seed {a.seed}' if a.config else ''}); BEV input {list(x.shape)}; dense part "
        f"{gflop:.2f} GFLOP ({fl['convs']} convs, 2 x multiply-adds from the layer shapes)",
        f"load average (1, 5, 15 min): start {' '.join(f'{v:.2f}' for v in load[0])}, "
        f"end {' '.join(f'{v:.2f}' for v in load[1])}",
        f"same-run ceilings at {a.threads} threads: Eigen SGEMM {fmt(sgemm[0])} before / "
        f"{fmt(sgemm[1])} after GFLOP/s; FMA peak {fmt(fma[0])} / {fmt(fma[1])} GFLOP/s",
        f"runtime stages (median ms): backbone {rt_stages['backbone']:.1f}, head {rt_stages['head']:.1f}; "
        f"torch {torch.__version__} (export, opset 13)",
        "ONNX model: DCNv2 replaced by a plain 3x3 conv of the same channels (no ONNX op; no "
        "bilinear sampling, so the engines' job is slightly cheaper); its offset/mask conv kept "
        f"as the extra output {DCN_EXTRA_OUTPUT!r}",
        f"median of {a.runs} runs after {a.warmup} warm-up; err = worst over outputs of "
        "max|engine - PyTorch| / max|PyTorch|",
        "",
        "| engine | settings | precision | median ms | best ms | GFLOP/s | / SGEMM | err | runtime speed-up |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    ceil_mean = statistics.mean(v for v in sgemm if v) if any(sgemm) else None
    for name, settings, prec, ms, best, err in rows:
        rate = gflop / ms * 1e3
        lines.append(f"| {name} | {settings} | {prec} | {ms:.1f} | {'-' if best is None else f'{best:.1f}'} | "
                     f"{rate:.1f} | {'-' if not ceil_mean else f'{rate / ceil_mean:.2f}'} | "
                     f"{'-' if err is None else f'{err:.1e}'} | "
                     f"{'-' if err is None else f'{ms / rt_ms:.2f}x'} |")
    f32 = [ms / rt_ms for _, _, prec, ms, _, err in rows if err is not None and prec.startswith("f32")]
    lines += ["", f"goal (>= 2x ahead of ONNX Runtime and OpenVINO, f32): "
                  f"{'met' if min(f32) >= 2 else 'NOT met'} (worst f32 speed-up {min(f32):.2f}x)"]
    text = "\n".join(lines)
    print(text)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(text + "\n")
    json.dump({"gflop": gflop, "runtime_ms": rt_ms, "rows": rows, "sgemm": sgemm, "fma": fma,
               "load": load}, sys.stderr)
    sys.stderr.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
