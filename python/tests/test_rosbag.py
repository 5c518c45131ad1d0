"""centernet3d.rosbag: PointCloud2 from ROS 1 and ROS 2 bags written by rosbags' own writers.

The KITTI frames of ../shared (CN3D_SHARED_DIR) go through every bag format when present;
otherwise seeded synthetic clouds do (said in the test's output). The CLI test needs the
centernet3d executable ($CN3D_CLI, set by ctest).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from centernet3d import rosbag  # noqa: E402
from centernet3d.batch_backend import read_points  # noqa: E402

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
CLOUD = "sensor_msgs/msg/PointCloud2"
FORMATS = ("ros1", "db3", "mcap")
F4, F8, U1, U2 = 7, 8, 2, 4
PYTHON_DIR = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    return Path(os.environ.get("CN3D_SHARED_DIR", PYTHON_DIR.parents[1] / "shared"))


def kitti_or_synthetic(count: int) -> tuple[list[np.ndarray], str]:
    frames = sorted((shared_dir() / "data/kitti/training/velodyne_reduced").glob("*.bin"))[:count]
    if len(frames) == count:
        return [read_points(f) for f in frames], "KITTI frames " + ", ".join(f.stem for f in frames)
    rng = np.random.default_rng(5)
    clouds = [np.concatenate([rng.uniform([0, -40, -3], [70, 40, 1], (20000 + 997 * i, 3)),
                              rng.uniform(0, 1, (20000 + 997 * i, 1))], axis=1).astype(np.float32)
              for i in range(count)]
    return clouds, f"synthetic clouds (no KITTI frames under {shared_dir()})"


# ---------------------------------------------------------------------------------------------
# Writing PointCloud2 messages of any layout


def layout(fields, point_step, big=False):
    """fields: [(name, datatype, offset)] -> a NumPy structured dtype of point_step bytes."""
    kinds = rosbag.POINTFIELD_DTYPES
    order = ">" if big else "<"
    return np.dtype({"names": [f[0] for f in fields],
                     "formats": [order + kinds[f[1]] for f in fields],
                     "offsets": [f[2] for f in fields], "itemsize": point_step})


def make_cloud(store, points, fields, point_step, *, big=False, height=1, row_pad=0,
               stamp_ns=0, extra=None):
    """A PointCloud2 of store's types with points [N, 4] (x, y, z, i) in the given layout.

    Fields named x, y, z, intensity take those columns; others get extra[name] or 0.
    """
    dtype = layout(fields, point_step, big)
    width = len(points) // height
    assert width * height == len(points)
    records = np.zeros(len(points), dtype)
    for name, column in (("x", 0), ("y", 1), ("z", 2), ("intensity", 3)):
        if name in dtype.names:
            records[name] = points[:, column]
    for name, values in (extra or {}).items():
        records[name] = values
    row_step = width * point_step + row_pad
    rows = np.zeros((height, row_step), np.uint8)
    rows[:, :width * point_step] = records.view(np.uint8).reshape(height, width * point_step)
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header_args = {"stamp": stamp, "frame_id": "velodyne"}
    if "seq" in types["std_msgs/msg/Header"].__dataclass_fields__:
        header_args["seq"] = 0
    point_field = types["sensor_msgs/msg/PointField"]
    return types[CLOUD](
        header=types["std_msgs/msg/Header"](**header_args), height=height, width=width,
        fields=[point_field(name=n, offset=o, datatype=d, count=1) for n, d, o in fields],
        is_bigendian=big, point_step=point_step, row_step=row_step,
        data=rows.reshape(-1), is_dense=False)


XYZI = [("x", F4, 0), ("y", F4, 4), ("z", F4, 8), ("intensity", F4, 12)]


def write_bag(path: Path, fmt: str, messages, topic="/velodyne_points", other_topic=None):
    """messages: [(timestamp ns, msg builder taking a typestore)] -> the bag's path."""
    store = ROS1 if fmt == "ros1" else ROS2
    if fmt == "ros1":
        path = path.with_suffix(".bag")
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.SQLITE3 if fmt == "db3" else StoragePlugin.MCAP
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conn = writer.add_connection(topic, CLOUD, typestore=store)
        if other_topic:
            writer.add_connection(other_topic, CLOUD, typestore=store)
        for timestamp, build in messages:
            msg = build(store)
            data = store.serialize_ros1(msg, CLOUD) if fmt == "ros1" else store.serialize_cdr(msg, CLOUD)
            writer.write(conn, timestamp, data)
    return path


def storage_file(bag: Path, fmt: str) -> Path:
    return bag if fmt == "ros1" else next(bag.glob(f"*.{fmt}"))


def kitti_bag(tmp_path, fmt, count=4):
    clouds, source = kitti_or_synthetic(count)
    print(f"bag of {source}")
    stamps = [1_600_000_000_000_000_000 + i * 100_000_000 for i in range(count)]
    messages = [(t, lambda store, p=p, t=t: make_cloud(store, p, XYZI, 16, stamp_ns=t - 5))
                for t, p in zip(stamps, clouds)]
    return write_bag(tmp_path / f"kitti-{fmt}", fmt, messages), clouds, stamps


# ---------------------------------------------------------------------------------------------
# Reading them back


@pytest.mark.parametrize("fmt", FORMATS)
def test_kitti_frames_through_each_bag_format(tmp_path, fmt):
    bag, clouds, stamps = kitti_bag(tmp_path, fmt)
    read = list(rosbag.read_clouds(bag))
    assert [c.timestamp for c in read] == stamps
    assert [c.stamp for c in read] == [t - 5 for t in stamps]
    for cloud, expected in zip(read, clouds):
        assert cloud.error is None and cloud.topic == "/velodyne_points"
        assert cloud.frame_id == "velodyne"
        assert cloud.points.dtype == np.float32 and cloud.points.flags.c_contiguous
        np.testing.assert_array_equal(cloud.points, expected)


@pytest.mark.parametrize("fmt", ("db3", "mcap"))
def test_lone_ros2_storage_file_without_metadata(tmp_path, fmt):
    bag, clouds, stamps = kitti_bag(tmp_path, fmt, count=2)
    lone = tmp_path / f"lone.{fmt}"
    storage_file(bag, fmt).rename(lone)
    read = list(rosbag.read_clouds(lone))
    assert [c.timestamp for c in read] == stamps
    for cloud, expected in zip(read, clouds):
        np.testing.assert_array_equal(cloud.points, expected)


def odd_layouts():
    """(name, fields, point_step, options, expected [N, 4] from the [N, 4] source)."""
    rng = np.random.default_rng(1)
    src = np.concatenate([rng.uniform(-50, 50, (60, 3)), rng.uniform(0, 1, (60, 1))], axis=1)
    f32 = src.astype(np.float32)
    no_i = f32.copy()
    no_i[:, 3] = 0
    byte_i = np.round(src[:, 3] * 255)
    as_u8 = f32.copy()
    as_u8[:, 3] = byte_i.astype(np.float32)
    nan_src = src.copy()
    nan_src[::7, 0] = np.nan  # organised clouds mark "no return" with NaN
    nan_src[3::11, 2] = np.inf
    nan_src[5, 3] = np.nan  # a NaN intensity alone keeps its point, at 0
    nan_expected = nan_src[np.isfinite(nan_src[:, :3]).all(axis=1)].astype(np.float32)
    nan_expected[np.isnan(nan_expected[:, 3]), 3] = 0
    return [
        ("float32 xyzi", XYZI, 16, {}, src, f32),
        ("padding fields", [("x", F4, 0), ("y", F4, 4), ("z", F4, 8), ("pad", F4, 12),
                            ("intensity", F4, 16), ("ring", U2, 20)], 32, {}, src, f32),
        ("float64 xyz", [("x", F8, 0), ("y", F8, 8), ("z", F8, 16), ("intensity", F4, 24)], 32,
         {}, src, src.astype(np.float64).astype(np.float32)),
        ("big-endian", XYZI, 16, {"big": True}, src, f32),
        ("big-endian float64", [("x", F8, 0), ("y", F8, 8), ("z", F8, 16), ("intensity", F8, 24)],
         32, {"big": True}, src, f32),
        ("intensity missing", [("x", F4, 0), ("y", F4, 4), ("z", F4, 8)], 12, {}, src, no_i),
        ("uint8 intensity", [("x", F4, 0), ("y", F4, 4), ("z", F4, 8), ("intensity", U1, 12)], 13,
         {}, np.concatenate([src[:, :3], byte_i[:, None]], axis=1), as_u8),
        ("fields out of order", [("intensity", F4, 0), ("z", F4, 4), ("x", F4, 8), ("y", F4, 12)],
         16, {}, src, f32),
        ("organised, row padding, NaN points", XYZI, 16, {"height": 6, "row_pad": 12}, nan_src,
         nan_expected),
    ]


@pytest.mark.parametrize("fmt", FORMATS)
def test_odd_layouts_through_bags(tmp_path, fmt):
    cases = odd_layouts()
    messages = [(1000 + i, lambda store, c=c: make_cloud(store, c[4], c[1], c[2], **c[3]))
                for i, c in enumerate(cases)]
    bag = write_bag(tmp_path / "odd", fmt, messages)
    read = list(rosbag.read_clouds(bag))
    assert len(read) == len(cases)
    for cloud, case in zip(read, cases):
        assert cloud.error is None, (case[0], cloud.error)
        np.testing.assert_array_equal(cloud.points, case[5], err_msg=case[0])


def test_intensity_scale():
    src = np.array([[1, 2, 3, 255], [4, 5, 6, 51]], np.float32)
    msg = make_cloud(ROS2, src, XYZI, 16)
    points = rosbag.cloud_to_points(msg, intensity_scale=1 / 255)
    np.testing.assert_allclose(points[:, 3], [1.0, 0.2], rtol=1e-6)


def test_bad_layouts_report_that_message_and_read_the_rest(tmp_path):
    good = np.ones((8, 4), np.float32)

    def broken(store, **change):
        msg = make_cloud(store, good, XYZI, 16)
        for key, value in change.items():
            setattr(msg, key, value)
        return msg

    point_field = ROS2.types["sensor_msgs/msg/PointField"]
    messages = [
        (1, lambda s: make_cloud(s, good, XYZI, 16)),
        (2, lambda s: make_cloud(s, good, [("x", F4, 0), ("y", F4, 4), ("intensity", F4, 12)], 16)),
        (3, lambda s: broken(s, row_step=64)),
        (4, lambda s: broken(s, width=9, row_step=144)),
        (5, lambda s: broken(s, fields=[point_field(name=n, offset=4 * i, datatype=9 if i else F4,
                                                    count=1) for i, n in enumerate("xyz")])),
        (6, lambda s: broken(s, fields=[point_field(name=n, offset=12, datatype=F8, count=1)
                                        for n in "xyz"])),
        (7, lambda s: make_cloud(s, good, XYZI, 16)),
    ]
    clouds = list(rosbag.read_clouds(write_bag(tmp_path / "bad", "db3", messages)))
    assert [c.timestamp for c in clouds] == list(range(1, 8))
    errors = {c.timestamp: c.error for c in clouds}
    assert errors[1] is None and errors[7] is None
    assert "no 'z' field" in errors[2]
    assert "row_step 64 is less than width 8" in errors[3]
    assert "data has 128 bytes, the layout needs 144" in errors[4]
    assert "unknown datatype 9" in errors[5]
    assert "overruns point_step 16" in errors[6]


def test_empty_cloud_gives_no_points():
    msg = make_cloud(ROS2, np.zeros((0, 4), np.float32), XYZI, 16)
    assert rosbag.cloud_to_points(msg).shape == (0, 4)


def test_topic_choice_and_bad_paths(tmp_path):
    one = np.zeros((4, 4), np.float32)
    bag = write_bag(tmp_path / "two", "mcap", [(1, lambda s: make_cloud(s, one, XYZI, 16))],
                    other_topic="/other_points")
    with pytest.raises(rosbag.BagError, match="several PointCloud2 topics.*--topic"):
        list(rosbag.read_clouds(bag))
    assert len(list(rosbag.read_clouds(bag, topic="/velodyne_points"))) == 1
    with pytest.raises(rosbag.BagError, match="no topic '/nope'"):
        list(rosbag.read_clouds(bag, topic="/nope"))
    with pytest.raises(rosbag.BagError, match="missing.bag: no such file"):
        list(rosbag.read_clouds(tmp_path / "missing.bag"))
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(rosbag.BagError, match="notes.txt: not a ROS bag"):
        list(rosbag.read_clouds(tmp_path / "notes.txt"))
    (tmp_path / "fake.bag").write_bytes(b"not a bag at all")
    with pytest.raises(rosbag.BagError, match="fake.bag"):
        list(rosbag.read_clouds(tmp_path / "fake.bag"))


# ---------------------------------------------------------------------------------------------
# Truncated bags: every complete message before the cut, then a clear error


@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_bag_reads_every_message_before_the_damage(tmp_path, fmt):
    bag, clouds, stamps = kitti_bag(tmp_path, fmt, count=5)
    store = ROS1 if fmt == "ros1" else ROS2
    file = storage_file(bag, fmt)
    content = file.read_bytes()
    # Cut in the middle of message 3's point data; messages 0-2 lie wholly before the cut.
    third = content.find(clouds[3][:64].tobytes())
    assert third > 0
    file.write_bytes(content[:third + 1000])
    read, error = [], None
    try:
        read.extend(rosbag.read_clouds(bag))
    except rosbag.BagError as err:
        error = str(err)
    assert error is not None, "a truncated bag must end in BagError"
    assert str(file.name) in error or str(bag) in error
    assert "damaged" in error
    if fmt == "db3":
        # SQLite keeps big blobs on overflow pages; the rows whose pages survive are read.
        assert 1 <= len(read) <= 3
    else:
        assert len(read) == 3
    assert f"the {len(read)} complete message(s)" in error or fmt == "db3"
    for cloud, expected, stamp in zip(read, clouds, stamps):
        assert cloud.timestamp == stamp
        np.testing.assert_array_equal(cloud.points, expected)
    del store


# ---------------------------------------------------------------------------------------------
# The command line: one result per message, the same boxes as `centernet3d detect`


def cli_or_skip() -> str:
    cli = os.environ.get("CN3D_CLI", str(PYTHON_DIR.parent / "build/release/host/centernet3d"))
    if not os.access(cli, os.X_OK):
        pytest.skip(f"no centernet3d executable at {cli} (set CN3D_CLI)")
    return cli


def tiny_model(tmp_path, cli) -> Path:
    model = tmp_path / "tiny.safetensors"
    subprocess.run([cli, "random-model", "--config", str(PYTHON_DIR.parent / "models/tiny-test.json"),
                    "--seed", "0", "--output", str(model)], check=True, capture_output=True)
    return model


def without_timing(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in ("timing_ms", "frame")}


def run_module(*args):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "centernet3d.rosbag", *args], env=env,
                          capture_output=True, text=True, check=False)


@pytest.mark.parametrize("fmt", ("ros1", "mcap"))
def test_cli_detects_every_message_like_centernet3d_detect(tmp_path, fmt):
    cli = cli_or_skip()
    model = tiny_model(tmp_path, cli)
    bag, clouds, stamps = kitti_bag(tmp_path, fmt, count=3)
    clouds = [c[::8].copy() for c in clouds]  # a smaller bag: the test is about the plumbing
    bag = write_bag(tmp_path / f"small-{fmt}", fmt,
                    [(t, lambda s, p=p: make_cloud(s, p, XYZI, 16)) for t, p in zip(stamps, clouds)])
    out = tmp_path / "out"
    proc = run_module("--bag", str(bag), "--model", str(model), "--output", str(out),
                      "--backend", "cli", "--cli", cli, "--batch", "2")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{t}.json" for t in stamps)
    frames = tmp_path / "frames"
    frames.mkdir()
    for t, points in zip(stamps, clouds):
        points.tofile(frames / f"{t}.bin")
    direct = tmp_path / "direct"
    subprocess.run([cli, "detect", "--model", str(model), "--points", str(frames), "--output",
                    str(direct)], check=True, capture_output=True)
    for t, points in zip(stamps, clouds):
        result = json.loads((out / f"{t}.json").read_text())
        assert result["timestamp"] == t and result["points"] == len(points)
        expected = json.loads((direct / f"{t}.json").read_text())
        assert without_timing({k: result[k] for k in expected}) == without_timing(expected)

    # A truncated bag: the messages before the damage get their results, the exit status is 1.
    file = storage_file(bag, fmt)
    content = file.read_bytes()
    file.write_bytes(content[:content.find(clouds[2][:64].tobytes()) + 100])
    cut_out = tmp_path / "cut"
    proc = run_module("--bag", str(bag), "--model", str(model), "--output", str(cut_out),
                      "--backend", "cli", "--cli", cli)
    assert proc.returncode == 1
    assert "damaged or truncated" in proc.stderr and str(file.name) in proc.stderr
    assert sorted(p.name for p in cut_out.iterdir()) == sorted(f"{t}.json" for t in stamps[:2])


def test_cli_reports_bad_arguments(tmp_path):
    proc = run_module("--bag", str(tmp_path / "none.bag"), "--model", str(tmp_path / "none.safetensors"),
                      "--output", str(tmp_path / "out"), "--backend", "cli", "--cli", "/bin/true")
    assert proc.returncode == 1
    assert "none.safetensors" in proc.stderr
