"""Checks of bench/compare_engines.py that need only PyTorch (+ torchvision): the FLOP count
against the layer shapes written out by hand, and the ONNX model's stand-in for DCNv2 against
torchvision's DCNv2 where the two must agree (zero offsets, mask 1).

  /usr/bin/python3 tools/reference/tests/run_tests.py bench/tests
"""

import json
import os

import _path  # noqa: F401
import numpy as np
import torch

import compare_engines
import config
import network
import random_model

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def tiny(width=16, hidden=8):
    with open(os.path.join(ROOT, "models", "tiny-test.json")) as f:
        cfg_json = json.load(f)
    cfg_json["network"].update(backbone_channels=width, head_channels=hidden)
    cfg = config.parse(cfg_json)
    return random_model.make(cfg, seed=5), cfg


def test_flop_count_is_the_layer_shapes():
    tensors, cfg = tiny()
    cb, h, w = 64 * 2, 6, 5                      # BEV: conv3 width x 2 depth cells
    c, hid = cfg.backbone_channels, cfg.head_channels
    module = compare_engines.DenseModule(compare_engines.DenseNetwork(tensors, cfg))
    with torch.no_grad(), compare_engines.count_flops() as fl:
        module(torch.randn(1, cb, h, w))
    hw, out = h * w, 4 * h * w
    backbone = 2 * 9 * hw * (cb * c + 3 * c * c + c * 27 + c * c) + 2 * 4 * hw * c * c
    outs = sum(random_model.head_channels(cfg).values())   # 14 for 3 classes, split head
    heads = 6 * 2 * 9 * out * c * hid + 2 * out * hid * outs
    assert fl["flops"] == backbone + heads, (fl["flops"], backbone + heads)
    assert fl["convs"] == 4 + 2 + 1 + 6 * 2


def test_dcn_stand_in_is_dcnv2_at_zero_offsets_and_unit_mask():
    tensors, cfg = tiny()
    tensors[network.DCN_OFFSET + ".weight"][:] = 0
    tensors[network.DCN_OFFSET + ".bias"][:18] = 0      # offsets 0
    tensors[network.DCN_OFFSET + ".bias"][18:] = 40     # sigmoid(40) = 1 in float32
    x = torch.randn(1, 128, 6, 5)
    plain = compare_engines.DenseNetwork(tensors, cfg)

    class Deformable(compare_engines.DenseNetwork):
        def dcnv2(self, x, om, weight, bias):
            self.offset_mask = om
            return network.dcnv2(x, om, weight, bias)

    with torch.no_grad():
        got = compare_engines.DenseModule(plain)(x)
        want = compare_engines.DenseModule(Deformable(tensors, cfg))(x)
    assert len(got) == len(want) == 7                   # 6 heads + the offset/mask map
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.numpy(), w.numpy(), rtol=1e-5, atol=1e-5)


def test_onnx_export_matches_pytorch_in_onnxruntime():
    try:
        import onnxruntime as ort
    except ImportError:
        print("  (onnxruntime not installed: bench/engines_setup.sh; skipped)")
        return
    import io
    tensors, cfg = tiny()
    module = compare_engines.DenseModule(compare_engines.DenseNetwork(tensors, cfg)).eval()
    x = torch.randn(1, 128, 6, 5)
    buf = io.BytesIO()
    with torch.no_grad():
        want = [t.numpy() for t in module(x)]
        torch.onnx.export(module, x, buf, input_names=["bev"], output_names=module.names,
                          opset_version=13)
    sess = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
    assert [o.name for o in sess.get_outputs()] == module.names
    got = sess.run(None, {"bev": x.numpy()})
    assert compare_engines.worst_error(got, want) < 1e-4
