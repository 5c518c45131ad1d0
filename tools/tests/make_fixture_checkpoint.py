#!/usr/bin/env python3
"""Writes the small CenterNet3D checkpoints that tools/convert_checkpoint.py is tested on.

PyTorch is not installed here, so this writes torch.save's two formats by hand, exactly as
torch does for an mmcv checkpoint dict {'meta', 'state_dict', 'optimizer'}: pickle protocol 2
whose tensors are torch._utils._rebuild_tensor_v2(storage, offset, size, stride, False,
OrderedDict()) with each storage a persistent id ('storage', torch.FloatStorage, key, 'cpu',
numel); in the zip format (torch >= 1.6) the pickle is archive/data.pkl and storage <key> is
archive/data/<key>; in the legacy format the pickle follows three small pickles (magic number,
protocol version, sys info) and is followed by the pickled list of storage keys and each
storage as an int64 element count plus its raw bytes.

The state_dict has the real key names of the training code (spec §6) at reduced widths
(encoder 4/4/4/4 channels, backbone 8, head 8, 1 class) so the fixtures stay small. Some
entries share one storage at an offset, as views saved by torch do. Values are seeded:
running this again gives the same bytes.

It also writes the fixtures' model config (centernet3d_tiny.json), the code form at these
widths, for the converter to check the tensors against.

usage: make_fixture_checkpoint.py [OUTPUT_DIR]   (default: tools/tests/fixtures)
"""

import collections
import io
import json
import os
import pickle
import struct
import sys
import types
import zipfile

import numpy as np

ENCODER = [4, 4, 4, 4]
BACKBONE = 8
HEAD = 8
CLASSES = 1
POINT_FEATURES = 4
BEV = ENCODER[3] * 2  # KITTI grid depth 40 -> 2 after the encoder
HERE = os.path.dirname(os.path.abspath(__file__))
BASE_CONFIG = os.path.join(HERE, "..", "..", "models", "kitti-car-code.json")

# Stand-ins for torch's globals so pickle writes GLOBAL 'torch FloatStorage' etc.
torch_module = types.ModuleType("torch")
utils_module = types.ModuleType("torch._utils")


def _make_storage_class(name):
    cls = type(name, (), {})
    cls.__module__ = "torch"
    setattr(torch_module, name, cls)
    return cls


FloatStorage = _make_storage_class("FloatStorage")
LongStorage = _make_storage_class("LongStorage")


def _rebuild_tensor_v2(*args):
    raise RuntimeError("never called")


_rebuild_tensor_v2.__module__ = "torch._utils"
utils_module._rebuild_tensor_v2 = _rebuild_tensor_v2
torch_module._utils = utils_module
sys.modules.setdefault("torch", torch_module)
sys.modules.setdefault("torch._utils", utils_module)


class FakeStorage:
    def __init__(self, key, array):
        self.key = key
        self.array = array
        self.cls = LongStorage if array.dtype == np.int64 else FloatStorage


class FakeTensor:
    def __init__(self, storage, offset, shape):
        self.storage, self.offset, self.shape = storage, offset, tuple(shape)

    def __reduce__(self):
        stride, step = [], 1
        for size in reversed(self.shape):
            stride.insert(0, step)
            step *= size
        return (_rebuild_tensor_v2,
                (self.storage, self.offset, self.shape, tuple(stride), False,
                 collections.OrderedDict()))


def state_dict_entries():
    """(name, shape, kind) in the training code's module order."""
    entries = []

    def bn(prefix, channels):
        for field in ("weight", "bias", "running_mean", "running_var"):
            entries.append(("%s.%s" % (prefix, field), (channels,), field))
        entries.append(("%s.num_batches_tracked" % prefix, (), "count"))

    c = ENCODER
    sparse = [("conv0", 0, POINT_FEATURES, c[0], (3, 3, 3)), ("conv0", 3, c[0], c[0], (3, 3, 3)),
              ("down0", 0, c[0], c[1], (3, 3, 3)), ("conv1", 0, c[1], c[1], (3, 3, 3)),
              ("conv1", 3, c[1], c[1], (3, 3, 3)), ("down1", 0, c[1], c[2], (3, 3, 3))]
    sparse += [("conv2", i, c[2], c[2], (3, 3, 3)) for i in (0, 3, 6)]
    sparse += [("down2", 0, c[2], c[3], (3, 3, 3))]
    sparse += [("conv3", i, c[3], c[3], (3, 3, 3)) for i in (0, 3, 6)]
    sparse += [("down3", 0, c[3], c[3], (3, 1, 1))]
    for stage, index, cin, cout, kernel in sparse:
        entries.append(("middle_encoder.%s.%d.weight" % (stage, index), kernel + (cin, cout), "w"))
        bn("middle_encoder.%s.%d" % (stage, index + 1), cout)
    for i in range(4):
        cin = BEV if i == 0 else BACKBONE
        entries.append(("backbone.blocks.0.%d.weight" % (3 * i), (BACKBONE, cin, 3, 3), "w"))
        bn("backbone.blocks.0.%d" % (3 * i + 1), BACKBONE)
    entries.append(("backbone.deblocks.0.0.conv.offset_mask_conv.weight", (27, BACKBONE, 3, 3), "w"))
    entries.append(("backbone.deblocks.0.0.conv.offset_mask_conv.bias", (27,), "b"))
    entries.append(("backbone.deblocks.0.0.conv.dcnv2.weight", (BACKBONE, BACKBONE, 3, 3), "w"))
    entries.append(("backbone.deblocks.0.0.conv.dcnv2.bias", (BACKBONE,), "b"))
    bn("backbone.deblocks.0.0.actf.0", BACKBONE)
    entries.append(("backbone.deblocks.0.1.weight", (BACKBONE, BACKBONE, 2, 2), "w"))
    bn("backbone.deblocks.0.2", BACKBONE)
    for module, out in (("center_pred", CLASSES), ("xy_pred", 2), ("z_pred", 1), ("dim_pred", 3),
                        ("dir_pred", 2), ("corner_pred", CLASSES)):
        entries.append(("bbox_head.%s.0.weight" % module, (HEAD, BACKBONE, 3, 3), "w"))
        entries.append(("bbox_head.%s.0.bias" % module, (HEAD,), "b"))
        entries.append(("bbox_head.%s.2.weight" % module, (out, HEAD, 1, 1), "w"))
        entries.append(("bbox_head.%s.2.bias" % module, (out,), "b"))
    return entries


def build_checkpoint():
    rng = np.random.default_rng(20210101)
    storages = []
    state = collections.OrderedDict()
    shared = None  # running_mean and running_var of each BN share one storage
    for name, shape, kind in state_dict_entries():
        count = int(np.prod(shape)) if shape else 1
        if kind == "count":
            array = np.array([1234], dtype=np.int64)
        elif kind == "running_var":
            array = rng.uniform(0.5, 1.5, count).astype(np.float32)
        elif kind == "weight" and len(shape) == 1:
            array = rng.uniform(0.8, 1.2, count).astype(np.float32)
        else:
            array = rng.uniform(-0.3, 0.3, count).astype(np.float32)
        if kind == "running_mean":
            shared = (name, array)
            continue
        if kind == "running_var" and shared is not None:
            storage = FakeStorage(str(len(storages)), np.concatenate([shared[1], array]))
            storages.append(storage)
            state[shared[0]] = FakeTensor(storage, 0, shape)
            state[name] = FakeTensor(storage, count, shape)
            shared = None
            continue
        storage = FakeStorage(str(len(storages)), array)
        storages.append(storage)
        state[name] = FakeTensor(storage, 0, shape)
    # An optimizer state with tensors of its own, as mmcv saves it.
    moment = FakeStorage(str(len(storages)), rng.uniform(-1, 1, 6).astype(np.float32))
    storages.append(moment)
    checkpoint = {
        "meta": {"mmcv_version": "1.2.4", "time": "Fri Jan  1 00:00:00 2021", "epoch": 80,
                 "iter": 74240, "CLASSES": ("Car",),
                 "config": "model = dict(type='CenterNet3D')  # reduced fixture"},
        "state_dict": state,
        "optimizer": {"state": {0: {"step": 10, "exp_avg": FakeTensor(moment, 0, (2, 3))}},
                      "param_groups": [{"lr": 0.001, "betas": (0.95, 0.99), "params": [0]}]},
    }
    return checkpoint, storages


class Pickler(pickle.Pickler):
    def __init__(self, file, legacy):
        super().__init__(file, protocol=2)
        self.legacy = legacy

    def persistent_id(self, obj):
        if isinstance(obj, FakeStorage):
            pid = ("storage", obj.cls, obj.key, "cpu", int(obj.array.size))
            return pid + (None,) if self.legacy else pid
        return None


def write_zip(path, checkpoint, storages):
    data = io.BytesIO()
    Pickler(data, legacy=False).dump(checkpoint)

    def add(archive, name, payload):
        info = zipfile.ZipInfo("archive/" + name, date_time=(2021, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_STORED
        archive.writestr(info, payload)

    with zipfile.ZipFile(path, "w") as archive:
        add(archive, "data.pkl", data.getvalue())
        add(archive, "byteorder", b"little")
        for storage in storages:
            add(archive, "data/" + storage.key, storage.array.astype("<" + storage.array.dtype.str[1:]).tobytes())
        add(archive, "version", b"3\n")


def write_legacy(path, checkpoint, storages):
    with open(path, "wb") as f:
        pickle.dump(0x1950A86A20F9469CFC6C, f, protocol=2)
        pickle.dump(1001, f, protocol=2)
        pickle.dump({"protocol_version": 1001, "little_endian": True,
                     "type_sizes": {"short": 2, "int": 4, "long": 4}}, f, protocol=2)
        Pickler(f, legacy=True).dump(checkpoint)
        pickle.dump([s.key for s in storages], f, protocol=2)
        for storage in storages:
            f.write(struct.pack("<q", storage.array.size))
            f.write(storage.array.tobytes())


def fixture_config():
    """The model config of the fixtures: the code form (models/kitti-car-code.json, KITTI's grid)
    at the fixtures' widths, which the converter checks the tensors against."""
    with open(BASE_CONFIG) as f:
        config = json.load(f)
    config["name"] = "centernet3d_tiny (converter test fixture)"
    config["classes"] = ["Car"]
    config["voxelization"]["num_point_features"] = POINT_FEATURES
    config["network"].update({"encoder_channels": ENCODER, "backbone_channels": BACKBONE,
                              "head_channels": HEAD, "head": "split", "velocity": False})
    return config


def config_text():
    return json.dumps(fixture_config(), indent=2) + "\n"


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "fixtures")
    checkpoint, storages = build_checkpoint()
    write_zip(os.path.join(out, "centernet3d_tiny.pth"), checkpoint, storages)
    write_legacy(os.path.join(out, "centernet3d_tiny_legacy.pth"), checkpoint, storages)
    with open(os.path.join(out, "centernet3d_tiny.json"), "w") as f:
        f.write(config_text())
    print("wrote %d state_dict entries, %d storages" % (len(checkpoint["state_dict"]), len(storages)))


if __name__ == "__main__":
    main()
