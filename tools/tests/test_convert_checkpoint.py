#!/usr/bin/env python3
"""Tests of tools/convert_checkpoint.py on the committed fixture checkpoints (no PyTorch)."""

import io
import json
import os
import pickle
import struct
import sys
import tempfile
import unittest
import zipfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import convert_checkpoint as cc  # noqa: E402
import make_fixture_checkpoint as fixture  # noqa: E402

FIXTURES = os.path.join(HERE, "fixtures")
BASE_CONFIG = os.path.join(HERE, "..", "..", "models", "kitti-car-code.json")


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + length])
    base = 8 + length
    tensors = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        begin, end = entry["data_offsets"]
        dtype = {"F32": "<f4", "I64": "<i8"}[entry["dtype"]]
        tensors[name] = np.frombuffer(data[base + begin:base + end], dtype=dtype).reshape(entry["shape"])
    return header["__metadata__"], tensors


def expected_values():
    checkpoint, _ = fixture.build_checkpoint()
    out = {}
    for name, tensor in checkpoint["state_dict"].items():
        count = int(np.prod(tensor.shape)) if tensor.shape else 1
        out[name] = tensor.storage.array[tensor.offset:tensor.offset + count].reshape(tensor.shape)
    return out


class ConvertCheckpointTest(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.TemporaryDirectory()
        with open(BASE_CONFIG) as f:
            self.base = json.load(f)

    def tearDown(self):
        self.dir.cleanup()

    def path(self, name):
        return os.path.join(self.dir.name, name)

    def test_fixtures_are_what_the_generator_writes(self):
        checkpoint, storages = fixture.build_checkpoint()
        fixture.write_zip(self.path("a.pth"), checkpoint, storages)
        fixture.write_legacy(self.path("b.pth"), checkpoint, storages)
        for mine, committed in (("a.pth", "centernet3d_tiny.pth"),
                                ("b.pth", "centernet3d_tiny_legacy.pth")):
            with open(self.path(mine), "rb") as f1, open(os.path.join(FIXTURES, committed), "rb") as f2:
                self.assertEqual(f1.read(), f2.read(), committed)

    def test_both_formats_convert_every_value(self):
        expected = expected_values()
        for name in ("centernet3d_tiny.pth", "centernet3d_tiny_legacy.pth"):
            out = self.path(name + ".safetensors")
            config, _, extra = cc.convert(os.path.join(FIXTURES, name), out, self.base)
            self.assertEqual(extra, [])
            metadata, tensors = read_safetensors(out)
            self.assertEqual(json.loads(metadata[cc.CONFIG_KEY]), config)
            self.assertEqual(sorted(tensors), sorted(expected))
            self.assertEqual(len(tensors), 147)
            for key, value in expected.items():
                self.assertEqual(tensors[key].shape, value.shape, key)
                np.testing.assert_array_equal(tensors[key], value, key)
            self.assertEqual(tensors["middle_encoder.conv0.1.num_batches_tracked"].dtype, np.int64)
            self.assertEqual(tensors["middle_encoder.conv0.1.num_batches_tracked"].shape, ())
            net = config["network"]
            self.assertEqual(net["encoder_channels"], fixture.ENCODER)
            self.assertEqual(net["backbone_channels"], fixture.BACKBONE)
            self.assertEqual(net["head_channels"], fixture.HEAD)
            self.assertEqual(net["head"], "split")
            self.assertFalse(net["velocity"])
            self.assertEqual(config["classes"], ["Car"])  # from meta CLASSES
            self.assertEqual(config["decode"]["kswarp"], "code")
            self.assertEqual(config["decode"]["box_convention"], "code")

    def test_spconv2_layout_is_transposed(self):
        reader = cc.read_checkpoint(os.path.join(FIXTURES, "centernet3d_tiny.pth"))
        tensors = cc.state_dict_of(reader)
        original = tensors["middle_encoder.conv0.0.weight"].copy()
        tensors["middle_encoder.conv0.0.weight"] = np.transpose(original, (4, 0, 1, 2, 3)).copy()
        cc.convert_sparse_layout(tensors, "auto")
        np.testing.assert_array_equal(tensors["middle_encoder.conv0.0.weight"], original)

    def test_class_count_mismatch_is_an_error(self):
        with self.assertRaisesRegex(cc.ConversionError, "1 classes but the names are"):
            cc.convert(os.path.join(FIXTURES, "centernet3d_tiny.pth"), self.path("x"), self.base,
                       classes=["Car", "Pedestrian"])

    def test_not_a_checkpoint(self):
        with open(self.path("junk.pth"), "wb") as f:
            f.write(b"this is not a checkpoint")
        with self.assertRaises(Exception):
            cc.convert(self.path("junk.pth"), self.path("x"), self.base)
        with zipfile.ZipFile(self.path("empty.pth"), "w") as z:
            z.writestr("archive/version", "3\n")
        with self.assertRaisesRegex(cc.ConversionError, "no single data.pkl"):
            cc.convert(self.path("empty.pth"), self.path("x"), self.base)

    def test_missing_storage(self):
        with zipfile.ZipFile(os.path.join(FIXTURES, "centernet3d_tiny.pth")) as src, \
                zipfile.ZipFile(self.path("cut.pth"), "w") as dst:
            for item in src.infolist():
                if item.filename != "archive/data/5":
                    dst.writestr(item, src.read(item.filename))
        with self.assertRaisesRegex(cc.ConversionError, "archive/data/5 is missing"):
            cc.convert(self.path("cut.pth"), self.path("x"), self.base)

    def test_unpickler_runs_no_code(self):
        # A pickle that would call os.system if globals were resolved normally.
        class Evil:
            def __reduce__(self):
                return (os.system, ("echo pwned > %s" % self.target,))
        Evil.target = self.path("pwned")
        payload = io.BytesIO()
        pickle.dump({"state_dict": {"x": Evil()}}, payload, protocol=2)
        with zipfile.ZipFile(self.path("evil.pth"), "w") as z:
            z.writestr("archive/data.pkl", payload.getvalue())
        with self.assertRaisesRegex(cc.ConversionError, "not a tensor"):
            cc.convert(self.path("evil.pth"), self.path("x"), self.base)
        self.assertFalse(os.path.exists(self.path("pwned")))

    def test_command_line(self):
        out = self.path("cli.safetensors")
        self.assertEqual(cc.main([os.path.join(FIXTURES, "centernet3d_tiny.pth"), out]), 0)
        self.assertTrue(os.path.getsize(out) > 0)
        self.assertEqual(cc.main([self.path("absent.pth"), out]), 1)


if __name__ == "__main__":
    unittest.main()
