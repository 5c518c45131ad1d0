#!/usr/bin/env python3
"""Convert an mmdetection3d / mmcv CenterNet3D checkpoint (.pth) to a centernet3d model file.

No PyTorch needed, only NumPy: tools/torch_checkpoint.py reads both torch.save formats without
running any code from the file. The tensors keep their state_dict names (spec §6), so the model
file is the checkpoint's own state_dict.

The config starts from --config (default: models/kitti-car-code.json, the training code's form).
The tensors fix point features, channel widths, head variant, velocity output and class count;
each of these must agree with the config where the config gives it (the point features always:
they are the input data's, and a 5-feature model would silently run on 4-feature KITTI files),
unless --network-from-checkpoint takes the network's widths, head variant and velocity from the
tensors. Every tensor is then checked against the shapes that config implies
(tools/model_spec.py, the runtime's table), so a width that one tensor says and another
contradicts is refused, naming both. Class names come from --classes, else the checkpoint's
meta['CLASSES'], else the config. The written file is read back and checked the same way (and
loaded by the runtime with --check-with BINARY) before it replaces OUTPUT; exit 0 means OUTPUT
loads. Every failure is one message naming the file and the problem, exit status 1.

usage: convert_checkpoint.py CHECKPOINT.pth OUTPUT.safetensors [--config C.json]
       [--classes Car,Pedestrian] [--drop-extra] [--network-from-checkpoint]
       [--spconv-layout auto|1|2] [--check-with path/to/centernet3d]
"""

import argparse
import collections
import json
import os
import struct
import subprocess
import sys

SYSTEM_PYTHON = "/usr/bin/python3"


def _numpy_or_exit():
    """`#!/usr/bin/env python3` may find an interpreter without NumPy (a pyenv or venv python):
    run again under Debian's python3 once if that one differs, else say what to install."""
    try:
        __import__("numpy")
        return
    except ImportError:
        pass
    here = os.path.realpath(sys.executable or "")
    if (os.environ.get("CN3D_CONVERTER_REEXEC") != "1" and os.access(SYSTEM_PYTHON, os.X_OK)
            and here != os.path.realpath(SYSTEM_PYTHON)):
        os.environ["CN3D_CONVERTER_REEXEC"] = "1"
        os.execv(SYSTEM_PYTHON, [SYSTEM_PYTHON, os.path.abspath(__file__)] + sys.argv[1:])
    sys.stderr.write(
        "convert_checkpoint: error: needs NumPy, which %s (Python %s) cannot import: install it "
        "(Debian: `apt-get install python3-numpy`, as scripts/install-deps.sh does; elsewhere "
        "`pip install numpy`); PyTorch is not needed\n" % (sys.executable, sys.version.split()[0]))
    sys.exit(1)


if __name__ == "__main__":
    _numpy_or_exit()

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(1, os.path.join(HERE, "reference"))  # safetensors_np: the independent reader

import model_spec  # noqa: E402
import safetensors_np  # noqa: E402
from torch_checkpoint import ConversionError, LazyTensor, read_checkpoint  # noqa: E402,F401

CONFIG_KEY = "centernet3d.config"
NETWORK_PREFIXES = ("middle_encoder.", "backbone.", "bbox_head.")
# The network fields the tensors fix; --network-from-checkpoint takes them from there.
NETWORK_FIELDS = ("encoder_channels", "backbone_channels", "head_channels", "head", "velocity")
SPARSE_LAYOUT = "[kD, kH, kW, Cin, Cout]"
CONV_LAYOUT = "[Cout, Cin, kH, kW]"
MAX_LISTED = 12  # problems listed in one error; the rest are counted


def state_dict_of(checkpoint):
    if isinstance(checkpoint, dict) and "state_dict" in checkpoint:
        state = checkpoint["state_dict"]
    else:
        state = checkpoint
    if not isinstance(state, dict) or not state:
        raise ConversionError("the checkpoint holds no state_dict")
    out = collections.OrderedDict()
    for name, value in state.items():
        if not isinstance(value, LazyTensor):
            raise ConversionError("state_dict entry %r is not a tensor" % (name,))
        if not isinstance(name, str):
            raise ConversionError("state_dict entry %r has a name that is not a string" % (name,))
        if name.startswith("module."):  # saved from DataParallel
            name = name[len("module."):]
        out[name] = value.materialize()
    return out


def convert_sparse_layout(tensors, layout):
    """spconv 1.x stores [kD, kH, kW, Cin, Cout]; spconv 2.x [Cout, kD, kH, kW, Cin]."""
    kernels = {(3, 3, 3), (3, 1, 1)}
    for name, array in tensors.items():
        if not name.startswith("middle_encoder.") or array.ndim != 5:
            continue
        looks_v2 = tuple(array.shape[1:4]) in kernels and tuple(array.shape[:3]) not in kernels
        if layout == "2" or (layout == "auto" and looks_v2):
            tensors[name] = np.ascontiguousarray(np.transpose(array, (1, 2, 3, 4, 0)))


def normalize_dtypes(tensors):
    """Floats become F32 (finite), num_batches_tracked an I64 scalar, other integers I64."""
    for name, array in list(tensors.items()):
        if name.endswith(".num_batches_tracked"):
            if array.size != 1:
                raise ConversionError("tensor %s has shape %s, expected a single count"
                                      % (name, list(array.shape)))
            tensors[name] = array.astype(np.int64).reshape(())
        elif array.dtype.kind == "f":
            converted = array.astype(np.float32)
            if not np.all(np.isfinite(converted)):
                raise ConversionError("tensor %s holds NaN or Inf (or overflows float32)" % name)
            tensors[name] = converted
        else:
            tensors[name] = array.astype(np.int64)


def _shape(tensors, name, ndim, layout):
    if name not in tensors:
        raise ConversionError("the checkpoint has no %s: not a CenterNet3D state_dict" % name)
    shape = tensors[name].shape
    if len(shape) != ndim:
        raise ConversionError("tensor %s has shape %s: it must have %d dimensions %s"
                              % (name, list(shape), ndim, layout))
    return [int(s) for s in shape]


def network_of(tensors):
    """What a few tensors say about the network: (point features, {NETWORK_FIELDS}, classes).
    The other tensors are checked against the config built from these (check_tensors)."""
    points = _shape(tensors, "middle_encoder.conv0.0.weight", 5, SPARSE_LAYOUT)[3]
    merge = "bbox_head.reg_pred.0.weight" in tensors
    network = {
        "encoder_channels": [_shape(tensors, "middle_encoder.conv%d.0.weight" % i, 5,
                                    SPARSE_LAYOUT)[4] for i in range(4)],
        "backbone_channels": _shape(tensors, "backbone.blocks.0.0.weight", 4, CONV_LAYOUT)[0],
        "head_channels": _shape(tensors, "bbox_head.center_pred.0.weight", 4, CONV_LAYOUT)[0],
        "head": "merge" if merge else "split",
    }
    if merge:
        network["velocity"] = _shape(tensors, "bbox_head.reg_pred.2.weight", 4, CONV_LAYOUT)[0] == 10
    else:
        network["velocity"] = "bbox_head.vel_pred.0.weight" in tensors
    classes = _shape(tensors, "bbox_head.center_pred.2.weight", 4, CONV_LAYOUT)[0]
    return points, network, classes


def build_config(base, base_name, tensors, classes, network_from_checkpoint=False):
    """The config to write: `base` with what the tensors fix, where it agrees (module doc)."""
    points, network, num_classes = network_of(tensors)
    config = json.loads(json.dumps(base))
    voxelization = config.setdefault("voxelization", {})
    given = voxelization.get("num_point_features")
    if given is not None and given != points:
        raise ConversionError(
            "the first sparse conv (middle_encoder.conv0.0.weight, shape %s) takes %d features "
            "per point but the config %s has voxelization.num_point_features %s: the model would "
            "run on point clouds it was not trained for; pass a --config for %d-feature points"
            % (list(tensors["middle_encoder.conv0.0.weight"].shape), points, base_name, given,
               points))
    voxelization["num_point_features"] = points
    net = config.setdefault("network", {})
    differ = ["network.%s is %s in the config, %s in the checkpoint"
              % (key, json.dumps(net[key]), json.dumps(value))
              for key, value in network.items() if key in net and net[key] != value]
    if differ and not network_from_checkpoint:
        raise ConversionError(
            "the checkpoint's network differs from the config %s: %s; pass a --config that "
            "describes this checkpoint, or --network-from-checkpoint to take these from the "
            "tensors" % (base_name, "; ".join(differ)))
    net.update(network)
    if classes is None:
        classes = config.get("classes", [])
    if len(classes) != num_classes:
        raise ConversionError(
            "the checkpoint's heatmaps have %d classes but the names are %s: pass --classes"
            % (num_classes, list(classes)))
    config["classes"] = list(classes)
    if "point_range" not in voxelization or "voxel_size" not in voxelization:
        raise ConversionError("the config %s has no voxelization.point_range / voxel_size"
                              % base_name)
    return config


def check_tensors(config, tensors, what):
    """Every tensor against the shapes `config` implies (model_spec); one error listing all."""
    found = model_spec.problems(config, tensors)
    if not found:
        return
    unknown = [n for n in tensors if n.startswith(NETWORK_PREFIXES)
               and n not in {name for name, _, _ in model_spec.expected_tensors(config)}]
    outside = [n for n in tensors if not n.startswith(NETWORK_PREFIXES)]
    hints = []
    if unknown:
        hints.append("%d unknown tensor(s) under middle_encoder./backbone./bbox_head. (%s): not "
                     "part of this network; --drop-extra drops only entries outside those"
                     % (len(unknown), unknown[0]))
    if outside:
        hints.append("%d entries outside the network (%s ...): --drop-extra drops them"
                     % (len(outside), outside[0]))
    listed = "\n  ".join(found[:MAX_LISTED])
    if len(found) > MAX_LISTED:
        listed += "\n  (and %d more)" % (len(found) - MAX_LISTED)
    raise ConversionError("%s does not fit the config (%s)%s:\n  %s" % (
        what, model_spec.describe(config), "".join("; " + h for h in hints), listed))


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    offset = 0
    blobs = []
    for name in sorted(tensors):
        array = tensors[name]
        if array.dtype == np.float32:
            dtype = "F32"
        elif array.dtype == np.int64:
            dtype = "I64"
        else:
            raise ConversionError("tensor %s has dtype %s" % (name, array.dtype))
        blob = np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": dtype, "shape": [int(s) for s in array.shape],
                        "data_offsets": [offset, offset + len(blob)]}
        offset += len(blob)
        blobs.append(blob)
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * ((8 - (8 + len(text)) % 8) % 8)
    with open(path, "wb") as out:
        out.write(struct.pack("<Q", len(text)))
        out.write(text)
        for blob in blobs:
            out.write(blob)


def validate_written(path, config, tensors, check_with=None):
    """Reads `path` back with an independent reader (tools/reference/safetensors_np.py) and checks
    it against the config in its own metadata (the runtime's checks, model_spec) and against
    what was meant to be written, value for value; then, with `check_with`, has the runtime load
    it (`centernet3d model-info`)."""
    try:
        written, metadata = safetensors_np.read(path)
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, struct.error) as e:
        raise ConversionError("the written file does not read back: %s" % e) from None
    if CONFIG_KEY not in metadata or json.loads(metadata[CONFIG_KEY]) != config:
        raise ConversionError("the written file's config is not the one converted")
    check_tensors(config, written, "the written file")
    for name, array in tensors.items():
        if written[name].dtype != array.dtype or not np.array_equal(written[name], array):
            raise ConversionError("tensor %s reads back different from what was written" % name)
    if check_with:
        run = subprocess.run([check_with, "model-info", "--model", path], capture_output=True,
                             text=True)
        if run.returncode != 0:
            lines = (run.stderr or run.stdout).strip().splitlines()
            raise ConversionError("the runtime (%s model-info) refuses the written file: %s"
                                  % (check_with, lines[-1] if lines else "exit %d" % run.returncode))


def convert(checkpoint_path, output_path, base_config, classes=None, drop_extra=False,
            spconv_layout="auto", network_from_checkpoint=False, base_name="given",
            check_with=None):
    """Converts and validates; returns (config, tensors, dropped entries). ConversionError (its
    message starting with the file it is about) on any problem; OUTPUT is then left as it was."""
    checkpoint = read_checkpoint(checkpoint_path)
    try:
        tensors = state_dict_of(checkpoint)
        if classes is None and isinstance(checkpoint, dict):
            meta = checkpoint.get("meta")
            if isinstance(meta, dict) and isinstance(meta.get("CLASSES"), (list, tuple)):
                classes = [str(c) for c in meta["CLASSES"]]
        extra = [n for n in tensors if not n.startswith(NETWORK_PREFIXES)]
        if drop_extra:
            for name in extra:
                del tensors[name]
        convert_sparse_layout(tensors, spconv_layout)
        normalize_dtypes(tensors)
        config = build_config(base_config, base_name, tensors, classes, network_from_checkpoint)
        check_tensors(config, tensors, "the state_dict")
    except (ConversionError, ValueError, TypeError) as e:
        raise ConversionError("%s: %s" % (checkpoint_path, e)) from None
    metadata = {CONFIG_KEY: json.dumps(config, sort_keys=True),
                "centernet3d.source": os.path.basename(checkpoint_path)}
    partial = output_path + ".partial"
    try:
        write_safetensors(partial, tensors, metadata)
        validate_written(partial, config, tensors, check_with)
        os.replace(partial, output_path)
    except ConversionError as e:
        raise ConversionError("%s: %s" % (output_path, e)) from None
    finally:
        if os.path.exists(partial):
            os.unlink(partial)
    return config, tensors, extra if drop_extra else []


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("output")
    parser.add_argument("--config", default=os.path.join(HERE, "..", "models", "kitti-car-code.json"),
                        help="base model config (default: models/kitti-car-code.json)")
    parser.add_argument("--classes", help="comma-separated class names (default: the "
                        "checkpoint's meta CLASSES, else the base config's)")
    parser.add_argument("--drop-extra", action="store_true",
                        help="drop state_dict entries outside middle_encoder/backbone/bbox_head")
    parser.add_argument("--network-from-checkpoint", action="store_true",
                        help="take encoder/backbone/head widths, head variant and velocity from "
                        "the tensors where the config says otherwise")
    parser.add_argument("--spconv-layout", choices=["auto", "1", "2"], default="auto")
    parser.add_argument("--check-with", metavar="CENTERNET3D",
                        help="a centernet3d binary that must load the written file (model-info)")
    args = parser.parse_args(argv)
    try:
        try:
            with open(args.config) as f:
                base = json.load(f)
        except ValueError as e:
            raise ConversionError("config %s is not valid JSON: %s" % (args.config, e)) from None
        if not isinstance(base, dict):
            raise ConversionError("config %s is not a JSON object" % args.config)
        classes = args.classes.split(",") if args.classes else None
        config, tensors, dropped = convert(
            args.checkpoint, args.output, base, classes, args.drop_extra, args.spconv_layout,
            args.network_from_checkpoint, os.path.relpath(args.config), args.check_with)
    except (ConversionError, OSError) as e:
        print("convert_checkpoint: error: %s" % e, file=sys.stderr)
        return 1
    if dropped:
        print("dropped %d entries outside the network (%s ...)" % (len(dropped), dropped[0]))
    print("wrote %s: %d tensors, classes %s, head %s, checked%s" % (
        args.output, len(tensors), ",".join(config["classes"]), config["network"]["head"],
        " and loaded by " + args.check_with if args.check_with else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
