"""The tensors a CenterNet3D model file must hold for its config: names, shapes and dtypes.

A numpy-only mirror of the runtime's `expected_tensors` (host/model/model_file.cpp, with the
topology of host/model/model_config.cpp's make_topology), so that tools/convert_checkpoint.py can
check a checkpoint against the config it writes, and the written file against both, where no
centernet3d binary is at hand. The config is the model file's JSON (docs/model-format.md):
`classes`, `voxelization.{num_point_features, point_range, voxel_size}` and
`network.{encoder_channels, backbone_channels, head_channels, head, velocity}`. When the
runtime's topology changes, this table changes with it (`convert_checkpoint` ctest: the
converted fixtures are loaded by the runtime too, so a drift fails there).
"""

import math

import numpy as np

F32, I64 = "F32", "I64"

# (stage, index, kind, output stage): the encoder's 14 layers in order; a strided layer's output
# width is that of the next stage (down3 keeps conv3's).
ENCODER_LAYERS = ([("conv0", 0, "subm", 0), ("conv0", 3, "subm", 0), ("down0", 0, "down", 1),
                   ("conv1", 0, "subm", 1), ("conv1", 3, "subm", 1), ("down1", 0, "down", 2)]
                  + [("conv2", i, "subm", 2) for i in (0, 3, 6)] + [("down2", 0, "down", 3)]
                  + [("conv3", i, "subm", 3) for i in (0, 3, 6)] + [("down3", 0, "down3", 3)])


def grid_depth(voxelization):
    """Voxels along z: llround((max - min) / size) on the config's float32 values."""
    lo, hi = (float(np.float32(voxelization["point_range"][i])) for i in (2, 5))
    size = float(np.float32(voxelization["voxel_size"][2]))
    return int(math.floor((hi - lo) / size + 0.5))


def encoder_output_depth(depth):
    """down0..down2: kernel 3, stride 2, padding 1; down3: kernel 3, stride 2, no padding."""
    for padding in (1, 1, 1, 0):
        span = depth + 2 * padding - 3
        depth = 0 if span < 0 else span // 2 + 1
    return depth


def head_modules(network, num_classes):
    """(module name, output channels) of the head, in the runtime's order."""
    velocity = bool(network.get("velocity", False))
    if network["head"] == "merge":
        return [("center_pred", num_classes), ("reg_pred", 10 if velocity else 8),
                ("corner_pred", num_classes)]
    modules = [("center_pred", num_classes), ("xy_pred", 2), ("z_pred", 1), ("dim_pred", 3),
               ("dir_pred", 2), ("corner_pred", num_classes)]
    return modules + ([("vel_pred", 2)] if velocity else [])


def bev_channels(config):
    """Input channels of the first backbone conv: encoder_channels[3] x the encoder's output depth."""
    depth = encoder_output_depth(grid_depth(config["voxelization"]))
    return int(config["network"]["encoder_channels"][3]) * depth, depth


def expected_tensors(config):
    """[(name, dtype, shape)] of every tensor a model file of `config` holds, nothing more."""
    net = config["network"]
    c = [int(v) for v in net["encoder_channels"]]
    b, h = int(net["backbone_channels"]), int(net["head_channels"])
    specs = []

    def batch_norm(prefix, channels):
        for field in ("weight", "bias", "running_mean", "running_var"):
            specs.append(("%s.%s" % (prefix, field), F32, (channels,)))
        specs.append((prefix + ".num_batches_tracked", I64, ()))

    cin = int(config["voxelization"]["num_point_features"])
    for stage, index, kind, out_stage in ENCODER_LAYERS:
        kernel = (3, 1, 1) if kind == "down3" else (3, 3, 3)
        cout = c[out_stage]
        specs.append(("middle_encoder.%s.%d.weight" % (stage, index), F32, kernel + (cin, cout)))
        batch_norm("middle_encoder.%s.%d" % (stage, index + 1), cout)
        cin = cout
    bev, _ = bev_channels(config)
    for i in range(4):
        specs.append(("backbone.blocks.0.%d.weight" % (3 * i), F32, (b, bev if i == 0 else b, 3, 3)))
        batch_norm("backbone.blocks.0.%d" % (3 * i + 1), b)
    dcn = "backbone.deblocks.0.0.conv."
    specs += [(dcn + "offset_mask_conv.weight", F32, (27, b, 3, 3)),
              (dcn + "offset_mask_conv.bias", F32, (27,)),
              (dcn + "dcnv2.weight", F32, (b, b, 3, 3)), (dcn + "dcnv2.bias", F32, (b,))]
    batch_norm("backbone.deblocks.0.0.actf.0", b)
    specs.append(("backbone.deblocks.0.1.weight", F32, (b, b, 2, 2)))
    batch_norm("backbone.deblocks.0.2", b)
    for module, out in head_modules(net, len(config["classes"])):
        prefix = "bbox_head." + module
        specs += [(prefix + ".0.weight", F32, (h, b, 3, 3)), (prefix + ".0.bias", F32, (h,)),
                  (prefix + ".2.weight", F32, (out, h, 1, 1)), (prefix + ".2.bias", F32, (out,))]
    return specs


def describe(config):
    """One line of what fixes the shapes, for error messages."""
    net = config["network"]
    bev, depth = bev_channels(config)
    return ("%d point features, encoder %s, backbone %d, head %d (%s%s), %d classes, BEV input "
            "%d = %d x depth %d" % (
                int(config["voxelization"]["num_point_features"]),
                "/".join(str(v) for v in net["encoder_channels"]), int(net["backbone_channels"]),
                int(net["head_channels"]), net["head"],
                ", velocity" if net.get("velocity") else "", len(config["classes"]), bev,
                int(net["encoder_channels"][3]), depth))


def problems(config, tensors):
    """What the runtime's loader would refuse in `tensors` (name -> numpy array) for `config`:
    missing, unexpected, mis-shaped or mis-typed tensors, non-finite values, negative variances
    or counts. A list of one-line messages, empty when the model loads."""
    found = []
    expected = expected_tensors(config)
    names = {name for name, _, _ in expected}
    for name, dtype, shape in expected:
        if name not in tensors:
            found.append("missing tensor '%s' (shape %s)" % (name, list(shape)))
            continue
        array = tensors[name]
        if tuple(array.shape) != shape:
            found.append("tensor '%s' has shape %s, expected %s" % (name, list(array.shape),
                                                                   list(shape)))
        want = np.float32 if dtype == F32 else np.int64
        if array.dtype != want:
            found.append("tensor '%s' has dtype %s, expected %s" % (name, array.dtype, dtype))
        elif dtype == F32 and not np.all(np.isfinite(array)):
            found.append("tensor '%s' holds NaN or Inf" % name)
        elif (dtype == I64 or name.endswith(".running_var")) and np.any(array < 0):
            found.append("tensor '%s' holds a negative value" % name)
    for name in sorted(set(tensors) - names):
        found.append("unexpected tensor '%s' (not part of this model)" % name)
    return found
