#!/usr/bin/env python3
"""Convert an mmdetection3d / mmcv CenterNet3D checkpoint (.pth) to a centernet3d model file.

No PyTorch needed: the .pth is read with zipfile + a restricted unpickler that rebuilds tensors
from their raw storages with numpy (no code from the file is ever run: any class it names other
than the few tensor/storage builders becomes an inert placeholder). Both torch.save formats are
read: the zip format of torch >= 1.6 (archive/data.pkl + archive/data/<key>) and the legacy
format before it (pickles followed by raw storages).

The tensors keep their state_dict names (spec §6), so the model file is the checkpoint's own
state_dict. The config starts from --config (default: models/kitti-car-code.json, the training
code's form) and takes from the tensors what they fix: point features, channel widths, class
count, head variant and velocity output. Class names come from --classes, else the checkpoint's
meta['CLASSES'], else the base config. The result is then loaded by `centernet3d model-info` to
validate it, if you like: the converter itself only checks what it needs.

usage: convert_checkpoint.py CHECKPOINT.pth OUTPUT.safetensors [--config C.json]
       [--classes Car,Pedestrian] [--drop-extra] [--spconv-layout auto|1|2]
"""

import argparse
import collections
import io
import json
import os
import pickle
import struct
import sys
import zipfile

import numpy as np

CONFIG_KEY = "centernet3d.config"
LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
NETWORK_PREFIXES = ("middle_encoder.", "backbone.", "bbox_head.")

STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "BFloat16Storage": "bfloat16",
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class ConversionError(Exception):
    pass


class StorageType:
    """Stands for torch.FloatStorage and friends: only its element type matters."""

    def __init__(self, name):
        self.name = name
        self.dtype = STORAGE_DTYPES[name]


class Storage:
    """A storage's bytes; filled at once (zip) or after the object pickle (legacy)."""

    def __init__(self, storage_type, numel):
        self.type = storage_type
        self.numel = numel
        self.array = None

    def fill(self, raw, big_endian=False):
        if self.type.dtype == "bfloat16":
            bits = np.frombuffer(raw, dtype=">u2" if big_endian else "<u2", count=self.numel)
            self.array = (bits.astype(np.uint32) << 16).view(np.float32)
            return
        dtype = np.dtype(self.type.dtype).newbyteorder(">" if big_endian else "<")
        if len(raw) < self.numel * dtype.itemsize:
            raise ConversionError("storage of %d elements is truncated" % self.numel)
        self.array = np.frombuffer(raw, dtype=dtype, count=self.numel).astype(
            np.dtype(self.type.dtype).newbyteorder("="))


class StorageView:
    """Legacy format: a storage that is a slice of another."""

    def __init__(self, base, offset, size):
        self.base, self.offset, self.size = base, offset, size


class LazyTensor:
    """torch._utils._rebuild_tensor_v2's arguments, materialised once the storages are read."""

    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset = storage, int(offset)
        self.size, self.stride = tuple(int(s) for s in size), tuple(int(s) for s in stride)

    def materialize(self):
        storage, offset = self.storage, self.offset
        if isinstance(storage, StorageView):
            offset += storage.offset
            storage = storage.base
        data = storage.array
        if data is None:
            raise ConversionError("a tensor's storage was never read")
        count = 1
        for s in self.size:
            count *= s
        if count == 0:
            return np.zeros(self.size, dtype=data.dtype)
        last = offset + sum((n - 1) * st for n, st in zip(self.size, self.stride))
        if offset < 0 or last >= data.size or min(self.stride, default=0) < 0:
            raise ConversionError("a tensor reaches outside its storage")
        view = np.lib.stride_tricks.as_strided(
            data[offset:], shape=self.size, strides=[st * data.itemsize for st in self.stride])
        return np.array(view, copy=True)


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False,
                       backward_hooks=None, metadata=None):
    return LazyTensor(storage, storage_offset, size, stride)


def _rebuild_tensor(storage, storage_offset, size, stride):
    return LazyTensor(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None, state=None):
    return data


def _placeholder(module, name):
    class Unknown:
        """An object of a class this converter does not load; it keeps its arguments only."""
        qualified_name = module + "." + name

        def __init__(self, *args, **kwargs):
            self.args = args

        def __setstate__(self, state):
            self.state = state

        def __setitem__(self, key, value):
            pass

        def append(self, value):
            pass

        def extend(self, values):
            pass

    return Unknown


class RestrictedUnpickler(pickle.Unpickler):
    SAFE = {
        ("collections", "OrderedDict"): collections.OrderedDict,
        ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
        ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
        ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
        ("torch._utils", "_rebuild_parameter_with_state"): _rebuild_parameter,
        ("builtins", "set"): set,
        ("builtins", "frozenset"): frozenset,
        ("builtins", "tuple"): tuple,
        ("builtins", "list"): list,
        ("builtins", "dict"): dict,
        ("__builtin__", "set"): set,
    }

    def __init__(self, file, load_storage):
        super().__init__(file, encoding="latin1")
        self.load_storage = load_storage
        self.storages = {}

    def find_class(self, module, name):
        if (module, name) in self.SAFE:
            return self.SAFE[(module, name)]
        if module == "torch" and name in STORAGE_DTYPES:
            return StorageType(name)
        return _placeholder(module, name)

    def persistent_load(self, pid):
        if not isinstance(pid, tuple) or not pid or pid[0] != "storage":
            raise ConversionError("unknown persistent id %r in the checkpoint" % (pid[:1],))
        storage_type, key = pid[1], str(pid[2])
        if not isinstance(storage_type, StorageType):
            raise ConversionError("storage %s has an unsupported type" % key)
        numel = int(pid[4])
        if key not in self.storages:
            storage = Storage(storage_type, numel)
            self.load_storage(key, storage)
            self.storages[key] = storage
        storage = self.storages[key]
        view = pid[5] if len(pid) > 5 else None
        if view is not None:  # legacy: (view_key, offset, view_size)
            view_key, offset, size = view
            return StorageView(storage, int(offset), int(size))
        return storage


def read_zip_checkpoint(path):
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        pickles = [n for n in names if n == "data.pkl" or n.endswith("/data.pkl")]
        if len(pickles) != 1:
            raise ConversionError("%s: no single data.pkl in the zip: not a torch.save file" % path)
        prefix = pickles[0][: -len("data.pkl")]
        big_endian = False
        if prefix + "byteorder" in names:
            big_endian = archive.read(prefix + "byteorder").decode().strip() == "big"

        def load_storage(key, storage):
            entry = prefix + "data/" + key
            if entry not in names:
                raise ConversionError("%s: storage %s is missing from the zip" % (path, entry))
            storage.fill(archive.read(entry), big_endian)

        with archive.open(pickles[0]) as f:
            return RestrictedUnpickler(io.BytesIO(f.read()), load_storage).load()


def read_legacy_checkpoint(path):
    with open(path, "rb") as f:
        data = f.read()
    stream = io.BytesIO(data)
    plain = RestrictedUnpickler(stream, None)
    if plain.load() != LEGACY_MAGIC:
        raise ConversionError("%s: neither a zip nor a legacy torch.save file" % path)
    RestrictedUnpickler(stream, None).load()  # protocol version
    sys_info = RestrictedUnpickler(stream, None).load()
    little = sys_info.get("little_endian", True) if isinstance(sys_info, dict) else True
    pending = []
    unpickler = RestrictedUnpickler(stream, lambda key, storage: pending.append(key))
    result = unpickler.load()
    keys = RestrictedUnpickler(stream, None).load()
    for key in keys:
        storage = unpickler.storages.get(str(key))
        header = stream.read(8)
        if storage is None or len(header) != 8:
            raise ConversionError("%s: truncated storage section" % path)
        (numel,) = struct.unpack("<q" if little else ">q", header)
        itemsize = 2 if storage.type.dtype == "bfloat16" else np.dtype(storage.type.dtype).itemsize
        raw = stream.read(numel * itemsize)
        storage.numel = numel
        storage.fill(raw, big_endian=not little)
    return result


def read_checkpoint(path):
    if zipfile.is_zipfile(path):
        return read_zip_checkpoint(path)
    return read_legacy_checkpoint(path)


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


def infer_config(base, tensors, classes):
    def shape(name):
        if name not in tensors:
            raise ConversionError("the checkpoint has no %s: not a CenterNet3D state_dict" % name)
        return tensors[name].shape

    config = json.loads(json.dumps(base))
    network = config.setdefault("network", {})
    config.setdefault("voxelization", {})["num_point_features"] = int(
        shape("middle_encoder.conv0.0.weight")[3])
    network["encoder_channels"] = [int(shape("middle_encoder.conv%d.0.weight" % i)[4])
                                   for i in range(4)]
    network["backbone_channels"] = int(shape("backbone.blocks.0.0.weight")[0])
    network["head_channels"] = int(shape("bbox_head.center_pred.0.weight")[0])
    merge = "bbox_head.reg_pred.0.weight" in tensors
    network["head"] = "merge" if merge else "split"
    if merge:
        network["velocity"] = int(shape("bbox_head.reg_pred.2.weight")[0]) == 10
    else:
        network["velocity"] = "bbox_head.vel_pred.0.weight" in tensors
    num_classes = int(shape("bbox_head.center_pred.2.weight")[0])
    if classes is None:
        classes = config.get("classes", [])
    if len(classes) != num_classes:
        raise ConversionError(
            "the checkpoint's heatmaps have %d classes but the names are %s: pass --classes"
            % (num_classes, list(classes)))
    config["classes"] = list(classes)
    return config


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


def convert(checkpoint_path, output_path, base_config, classes=None, drop_extra=False,
            spconv_layout="auto"):
    checkpoint = read_checkpoint(checkpoint_path)
    tensors = state_dict_of(checkpoint)
    if classes is None and isinstance(checkpoint, dict):
        meta = checkpoint.get("meta")
        if isinstance(meta, dict) and isinstance(meta.get("CLASSES"), (list, tuple)):
            classes = [str(c) for c in meta["CLASSES"]]
    extra = [n for n in tensors if not n.startswith(NETWORK_PREFIXES)]
    if extra and drop_extra:
        for name in extra:
            del tensors[name]
    convert_sparse_layout(tensors, spconv_layout)
    for name, array in list(tensors.items()):
        if name.endswith(".num_batches_tracked"):
            tensors[name] = array.astype(np.int64).reshape(())
        elif array.dtype.kind == "f":
            converted = array.astype(np.float32)
            if not np.all(np.isfinite(converted)):
                raise ConversionError("tensor %s holds NaN or Inf (or overflows float32)" % name)
            tensors[name] = converted
        else:
            tensors[name] = array.astype(np.int64)
    config = infer_config(base_config, tensors, classes)
    metadata = {CONFIG_KEY: json.dumps(config, sort_keys=True),
                "centernet3d.source": os.path.basename(checkpoint_path)}
    write_safetensors(output_path, tensors, metadata)
    return config, tensors, extra


def main(argv=None):
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("output")
    parser.add_argument("--config", default=os.path.join(here, "..", "models", "kitti-car-code.json"),
                        help="base model config (default: models/kitti-car-code.json)")
    parser.add_argument("--classes", help="comma-separated class names (default: the "
                        "checkpoint's meta CLASSES, else the base config's)")
    parser.add_argument("--drop-extra", action="store_true",
                        help="drop state_dict entries outside middle_encoder/backbone/bbox_head")
    parser.add_argument("--spconv-layout", choices=["auto", "1", "2"], default="auto")
    args = parser.parse_args(argv)
    try:
        with open(args.config) as f:
            base = json.load(f)
        classes = args.classes.split(",") if args.classes else None
        config, tensors, extra = convert(args.checkpoint, args.output, base, classes,
                                         args.drop_extra, args.spconv_layout)
    except (ConversionError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as e:
        print("convert_checkpoint: error: %s" % e, file=sys.stderr)
        return 1
    if extra and not args.drop_extra:
        print("convert_checkpoint: warning: %d entries outside the network (%s ...) kept; the "
              "runtime will reject them (use --drop-extra)" % (len(extra), extra[0]),
              file=sys.stderr)
    print("wrote %s: %d tensors, classes %s, head %s" % (
        args.output, len(tensors), ",".join(config["classes"]), config["network"]["head"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
