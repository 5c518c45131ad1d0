#!/usr/bin/env python3
"""Tests of tools/convert_checkpoint.py on the committed fixture checkpoints (no PyTorch)."""

import io
import json
import os
import pickle
import struct
import subprocess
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
FIXTURE_CONFIG = os.path.join(FIXTURES, "centernet3d_tiny.json")
CONVERTER = os.path.join(HERE, "..", "convert_checkpoint.py")
TINY = os.path.join(FIXTURES, "centernet3d_tiny.pth")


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
        with open(FIXTURE_CONFIG) as f:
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
        with open(FIXTURE_CONFIG) as f:
            self.assertEqual(f.read(), fixture.config_text())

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
        with self.assertRaisesRegex(cc.ConversionError, "junk.pth: a text file"):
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
        self.assertEqual(cc.main([TINY, out, "--config", FIXTURE_CONFIG]), 0)
        self.assertTrue(os.path.getsize(out) > 0)
        self.assertEqual(cc.main([self.path("absent.pth"), out]), 1)


def write_modified(path, change, legacy=False):
    """The fixture checkpoint with `change(state_dict, storages)` applied, written to `path`."""
    checkpoint, storages = fixture.build_checkpoint()
    change(checkpoint["state_dict"], storages)
    (fixture.write_legacy if legacy else fixture.write_zip)(path, checkpoint, storages)


def put(state, storages, name, shape):
    """Sets `name` to a tensor of `shape` on a storage of its own."""
    count = int(np.prod(shape)) if shape else 1
    storage = fixture.FakeStorage(str(len(storages)), np.linspace(0.5, 1.5, count, dtype=np.float32))
    storages.append(storage)
    state[name] = fixture.FakeTensor(storage, 0, shape)


class BadInputTest(unittest.TestCase):
    """Each bad input (issue 14) is one ConversionError naming the file and the problem."""

    def setUp(self):
        self.dir = tempfile.TemporaryDirectory()
        with open(FIXTURE_CONFIG) as f:
            self.base = json.load(f)
        self.out = self.path("out.safetensors")

    def tearDown(self):
        self.dir.cleanup()

    def path(self, name):
        return os.path.join(self.dir.name, name)

    def write(self, name, data):
        with open(self.path(name), "wb") as f:
            f.write(data)
        return self.path(name)

    def refused(self, source, pattern, **options):
        with self.assertRaisesRegex(cc.ConversionError, pattern) as caught:
            cc.convert(source, self.out, options.pop("base", self.base), **options)
        self.assertTrue(str(caught.exception).startswith(source + ": "), str(caught.exception))
        self.assertFalse(os.path.exists(self.out))
        self.assertFalse(os.path.exists(self.out + ".partial"))
        return str(caught.exception)

    def modified(self, change, legacy=False):
        write_modified(self.path("modified.pth"), change, legacy)
        return self.path("modified.pth")

    def test_truncated_zip(self):
        with open(TINY, "rb") as f:
            data = f.read()
        self.refused(self.write("cut.pth", data[:len(data) // 2]),
                     r"a zip archive \(the torch >= 1.6 format\) without its end .*truncated at "
                     r"%d bytes" % (len(data) // 2))

    def test_damaged_zip_member(self):
        with zipfile.ZipFile(TINY) as archive:
            info = archive.getinfo("archive/data.pkl")
        with open(TINY, "rb") as f:
            data = bytearray(f.read())
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
        data[start + 100] ^= 0xFF
        self.refused(self.write("crc.pth", bytes(data)), r"a damaged zip-format checkpoint .*CRC")

    def test_truncated_legacy(self):
        with open(os.path.join(FIXTURES, "centernet3d_tiny_legacy.pth"), "rb") as f:
            data = f.read()
        for keep in (40, len(data) // 3, len(data) - 10):
            self.refused(self.write("cut.pth", data[:keep]), r"ends early|truncated")

    def test_empty_file(self):
        self.refused(self.write("empty.pth", b""), r"the file is empty \(0 bytes\)")

    def test_text_file(self):
        self.refused(self.write("notes.pth", "model = dict(type='CenterNet3D')\nü\n".encode()),
                     r"a text file \(starting \"model = dict")

    def test_random_bytes(self):
        data = bytearray(np.random.default_rng(5).integers(0, 256, 4096, dtype=np.uint8).tobytes())
        data[0] = 0x17  # not a zip, pickle or safetensors start
        self.refused(self.write("random.pth", bytes(data)),
                     r"neither a zip-format .* nor a legacy torch.save file \(it starts with bytes 17 ")
        data[:2] = b"\x80\x02"  # a pickle header, then garbage
        self.refused(self.write("random.pth", bytes(data)), r"a damaged legacy-format checkpoint")

    def test_safetensors_given_as_input(self):
        model = self.path("model.safetensors")
        cc.convert(TINY, model, self.base)
        self.refused(model, r"a safetensors file \(a converted model\?\)")

    def test_tensor_with_too_few_dimensions(self):
        self.refused(self.modified(lambda st, sg: put(st, sg, "middle_encoder.conv0.0.weight",
                                                      (3, 3, 3, 4))),
                     r"middle_encoder.conv0.0.weight has shape \[3, 3, 3, 4\]: it must have 5 "
                     r"dimensions \[kD, kH, kW, Cin, Cout\]")
        self.refused(self.modified(lambda st, sg: put(st, sg, "backbone.blocks.0.0.weight", (8, 8))),
                     r"backbone.blocks.0.0.weight has shape \[8, 8\]: it must have 4 dimensions")
        self.refused(self.modified(lambda st, sg: put(st, sg, "bbox_head.xy_pred.0.weight",
                                                      (8, 8, 9))),
                     r"tensor 'bbox_head.xy_pred.0.weight' has shape \[8, 8, 9\], expected "
                     r"\[8, 8, 3, 3\]")
        self.refused(self.modified(lambda st, sg: put(st, sg, "backbone.blocks.0.1.weight", ())),
                     r"tensor 'backbone.blocks.0.1.weight' has shape \[\], expected \[8\]")

    def test_point_features_must_match_the_config(self):
        five = self.modified(lambda st, sg: put(st, sg, "middle_encoder.conv0.0.weight",
                                                (3, 3, 3, 5, 4)))
        for taking in (False, True):
            self.refused(five, r"takes 5 features per point but the config .* has "
                         r"voxelization.num_point_features 4", network_from_checkpoint=taking)

    def test_widths_are_checked_across_tensors(self):
        message = self.refused(
            self.modified(lambda st, sg: put(st, sg, "middle_encoder.conv0.3.weight",
                                             (3, 3, 3, 8, 4))),
            r"the state_dict does not fit the config \(4 point features, encoder 4/4/4/4, ")
        self.assertIn("tensor 'middle_encoder.conv0.3.weight' has shape [3, 3, 3, 8, 4], expected "
                      "[3, 3, 3, 4, 4]", message)
        self.refused(self.modified(lambda st, sg: put(st, sg, "middle_encoder.conv1.1.running_var",
                                                      (5,))),
                     r"tensor 'middle_encoder.conv1.1.running_var' has shape \[5\], expected \[4\]")
        self.refused(self.modified(lambda st, sg: put(st, sg, "bbox_head.dim_pred.0.weight",
                                                      (8, 6, 3, 3))),
                     r"'bbox_head.dim_pred.0.weight' has shape \[8, 6, 3, 3\], expected \[8, 8, 3, 3\]")
        # The grid depth of the config fixes the BEV width the backbone takes: z in [-3, 3] at
        # 0.1 m is 60 voxels, 3 after the encoder, so 4 x 3 = 12 channels, not the fixture's 8.
        deep = json.loads(json.dumps(self.base))
        deep["voxelization"]["point_range"][5] = 3
        self.refused(TINY, r"(?s)BEV input 12 = 4 x depth 3.*'backbone.blocks.0.0.weight' has shape "
                     r"\[8, 8, 3, 3\], expected \[8, 12, 3, 3\]", base=deep)

    def test_network_must_match_the_config_or_be_taken(self):
        with open(BASE_CONFIG) as f:
            code = json.load(f)
        self.refused(TINY, r"network differs from the config given: network.encoder_channels is "
                     r"\[16, 32, 64, 64\] in the config, \[4, 4, 4, 4\] in the checkpoint; "
                     r"network.backbone_channels is 128 .* --network-from-checkpoint", base=code)
        config, _, _ = cc.convert(TINY, self.out, code, network_from_checkpoint=True)
        self.assertEqual(config["network"]["encoder_channels"], fixture.ENCODER)
        self.assertEqual(config["network"]["backbone_channels"], fixture.BACKBONE)

    def test_unknown_network_keys_survive_drop_extra(self):
        def add(state, storages):
            put(state, storages, "bbox_head.extra_pred.0.weight", (8, 8, 3, 3))
            put(state, storages, "backbone.neck.weight", (8,))
        message = self.refused(self.modified(add), r"2 unknown tensor\(s\) under "
                               r"middle_encoder./backbone./bbox_head.", drop_extra=True)
        self.assertIn("unexpected tensor 'backbone.neck.weight'", message)
        self.assertIn("unexpected tensor 'bbox_head.extra_pred.0.weight'", message)

    def test_entries_outside_the_network_need_drop_extra(self):
        outside = self.modified(lambda st, sg: put(st, sg, "neck.conv.weight", (2, 2)))
        self.refused(outside, r"1 entries outside the network \(neck.conv.weight ...\): "
                     r"--drop-extra drops them")
        _, tensors, dropped = cc.convert(outside, self.out, self.base, drop_extra=True)
        self.assertEqual(dropped, ["neck.conv.weight"])
        self.assertEqual(len(tensors), 147)

    def test_a_failed_conversion_leaves_the_output_alone(self):
        with open(self.out, "wb") as f:
            f.write(b"previous model")
        with self.assertRaises(cc.ConversionError):
            cc.convert(self.write("empty.pth", b""), self.out, self.base)
        with open(self.out, "rb") as f:
            self.assertEqual(f.read(), b"previous model")

    def test_the_runtime_check_can_refuse(self):
        fake = self.path("centernet3d")
        with open(fake, "w") as f:
            f.write("#!/bin/sh\necho \"$3: missing tensor 'x'\" >&2\nexit 1\n")
        os.chmod(fake, 0o755)
        with self.assertRaisesRegex(cc.ConversionError, r"out.safetensors: the runtime \(.*centernet3d "
                                    r"model-info\) refuses the written file: .*missing tensor 'x'"):
            cc.convert(TINY, self.out, self.base, check_with=fake)
        self.assertFalse(os.path.exists(self.out))
        self.assertFalse(os.path.exists(self.out + ".partial"))

    def test_command_line_says_one_error_without_traceback(self):
        bad = [self.write("empty.pth", b""), self.write("notes.pth", b"hello\n"),
               self.modified(lambda st, sg: put(st, sg, "middle_encoder.conv0.0.weight", (3, 3)))]
        for source in bad:
            run = subprocess.run([sys.executable, CONVERTER, source, self.out, "--config",
                                  FIXTURE_CONFIG], capture_output=True, text=True)
            self.assertEqual(run.returncode, 1, run.stderr)
            self.assertTrue(run.stderr.startswith("convert_checkpoint: error: %s: " % source),
                            run.stderr)
            self.assertNotIn("Traceback", run.stderr)
        run = subprocess.run([sys.executable, CONVERTER, TINY, self.out, "--config",
                              self.write("bad.json", b"{")], capture_output=True, text=True)
        self.assertEqual(run.returncode, 1)
        self.assertIn("bad.json is not valid JSON", run.stderr)

    def test_without_numpy_it_says_what_to_install(self):
        probe = subprocess.run([sys.executable, "-S", "-c", "import numpy"], capture_output=True)
        if probe.returncode == 0:
            self.skipTest("this python finds numpy even without site-packages")
        env = dict(os.environ, CN3D_CONVERTER_REEXEC="1")  # no second try under /usr/bin/python3
        run = subprocess.run([sys.executable, "-S", CONVERTER, TINY, self.out], env=env,
                             capture_output=True, text=True)
        self.assertEqual(run.returncode, 1)
        self.assertIn("needs NumPy", run.stderr)
        self.assertIn("apt-get install python3-numpy", run.stderr)
        self.assertNotIn("Traceback", run.stderr)


if __name__ == "__main__":
    unittest.main()
