#!/usr/bin/env python3
"""CI parity with the independent PyTorch + spconv reference (issue 7), without PyTorch.

  check_reference_golden.py CENTERNET3D GOLDEN.json [GOLDEN.json ...]

Each golden file was made by tools/reference/make_golden.py: the reference's boxes and its
dumped tensors' values at seeded random positions, for a random-weight model given by its seed
(or a model file of the repository, checked by its sha256) and a synthetic scene given by its
seed. This regenerates the model and the scene with the runtime's own CLI (`random-model`,
`synth`, with `--scene` when the golden names one: two files here were made from the legacy
scene), runs `detect --dump`, and checks issue 7's tolerances: every sampled
value within 1e-4 x max|reference| of its tensor (make_golden.py samples no confidence pixel that
tools/reference/compare.py would excuse: code-form near-integer corners, paper-form
ill-conditioned headings); the same boxes in the same order with the same classes, scores within
1e-4, centres and sizes within 1e-3 m (velocities within 1e-3 m/s), yaw within 1e-3 rad (mod 2 pi).
Prints the worst ratio per tensor. Exits 1 on any failure.
"""

import hashlib
import json
import os
import struct
import subprocess
import sys
import tempfile

import numpy as np

from box_compare import compare_boxes  # the box tolerances

VALUE_TOLERANCE = 1e-4  # x max|reference| of the tensor


def read_safetensors(path):
    data = open(path, "rb").read()
    (length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + length])
    tensors = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        begin, end = entry["data_offsets"]
        assert entry["dtype"] == "F32", (name, entry["dtype"])
        tensors[name] = np.frombuffer(data[8 + length + begin:8 + length + end], dtype="<f4").reshape(
            entry["shape"])
    return tensors


def check(cli, golden_path, tmp):
    golden = json.load(open(golden_path))
    name = os.path.basename(golden_path)
    model = os.path.join(tmp, "model.safetensors")
    frame = os.path.join(tmp, "frame.bin")
    dump = os.path.join(tmp, "dump.safetensors")
    quiet = {"stdout": subprocess.DEVNULL}
    if "model" in golden:   # a model file of the repository, e.g. the shipped trained model
        model = golden["model"]
        with open(model, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
        if digest != golden["model_sha256"]:
            return [f"{name}: {model} is not the file this golden was made from (sha256 {digest}, "
                    f"golden {golden['model_sha256']}): regenerate it with tools/reference/"
                    f"make_golden.py --centernet3d CLI --model {model} --synth-seed {golden['synth_seed']} "
                    f"--output {golden_path}"]
    else:
        subprocess.run([cli, "random-model", "--config", golden["config"], "--seed",
                        str(golden["model_seed"]), "--output", model], check=True, **quiet)
    # "synth_scene": the generator the golden's scene came from (absent: `synth`'s default).
    scene = ["--scene", golden["synth_scene"]] if "synth_scene" in golden else []
    subprocess.run([cli, "synth", "--seed", str(golden["synth_seed"]), "--features",
                    str(golden.get("point_features", 4)), *scene, "--output", frame], check=True,
                   **quiet)
    out = subprocess.run([cli, "detect", "--model", model, "--points", frame, "--dump", dump],
                         check=True, capture_output=True, text=True)
    boxes = json.loads(out.stdout)["boxes"]
    tensors = read_safetensors(dump)

    failures = []
    for tensor, ref in sorted(golden["tensors"].items()):
        if tensor not in tensors:
            failures.append(f"{tensor}: missing from the runtime's dump")
            continue
        actual = tensors[tensor]
        if list(actual.shape) != ref["shape"]:
            failures.append(f"{tensor}: shape {list(actual.shape)} != reference {ref['shape']}")
            continue
        values = actual.reshape(-1)[np.asarray(ref["index"], dtype=np.int64)].astype(np.float64)
        worst = float(np.max(np.abs(values - np.asarray(ref["value"], dtype=np.float64)))) if ref["index"] else 0.0
        ratio = worst / max(ref["max_abs"], 1e-30)
        status = "ok  " if ratio <= VALUE_TOLERANCE else "FAIL"
        print(f"{name}: {status} {tensor:16s} worst ratio {ratio:.2e} ({len(ref['index'])} values)")
        if ratio > VALUE_TOLERANCE:
            failures.append(f"{tensor}: worst |diff| / max|ref| = {ratio:.3e} > {VALUE_TOLERANCE}")

    worst, box_failures = compare_boxes(boxes, golden["boxes"])
    failures += box_failures
    print(f"{name}: boxes {len(boxes)}, worst score {worst['score']:.2e}, "
          f"box {worst['metre']:.2e} m, yaw {worst['yaw']:.2e} rad")
    return [f"{name}: {f}" for f in failures]


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    cli = sys.argv[1]
    failures = []
    for golden in sys.argv[2:]:
        with tempfile.TemporaryDirectory() as tmp:
            failures += check(cli, golden, tmp)
    for failure in failures:
        print("FAIL", failure)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
