"""sensor_msgs/PointCloud2 messages from ROS 1 and ROS 2 bags as float32 [N, 4] point arrays.

Reads ROS 1 ``.bag`` files and ROS 2 bags (a folder with ``metadata.yaml`` and its ``.db3`` or
``.mcap`` files, or one such file alone) with the pure-Python ``rosbags`` library; no ROS
install is needed. Each message's field layout is honoured: field offsets and datatypes
(int8 ... float64), ``point_step``, ``row_step`` (rows may end in padding), ``is_bigendian``,
fields in any order, padding fields between them. Points whose x, y or z is not finite (the
NaN "no return" of organised clouds) are dropped; a missing intensity field reads as 0, and a
non-finite intensity as 0.

A bag that ends early (a recorder killed mid-write: no index, a cut chunk or page) is read in
file order up to the damage: every complete message before it is yielded, then ``BagError``
names the bag and what is wrong.

Usage::

    for cloud in read_clouds("drive.bag", topic="/velodyne_points"):
        if cloud.error:            # this message's layout is unusable; the others still come
            print(cloud.timestamp, cloud.error)
        else:
            detector.detect(cloud.points)

``python -m centernet3d.rosbag --bag drive.bag --model car.safetensors --output results/``
runs detection over every message and writes one ``<timestamp>.json`` per message.
"""

from __future__ import annotations

import bz2
import dataclasses
import io
import sqlite3
import struct
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

POINTCLOUD2_TYPES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")

# sensor_msgs/PointField datatype constants -> NumPy type (byte order added per message).
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

# Names an intensity-like field goes by in common drivers, tried in this order.
INTENSITY_NAMES = ("intensity", "i", "reflectance", "reflectivity")


class BagError(Exception):
    """A bag that cannot be read, or the damage that ended its reading."""


@dataclasses.dataclass
class Cloud:
    """One PointCloud2 message.

    ``timestamp`` is the bag's record time in nanoseconds (the key results are written under);
    ``stamp`` is the message header's stamp in nanoseconds. ``points`` is float32 [N, 4]
    (x, y, z, intensity), or None with ``error`` saying why this message could not be used.
    """

    timestamp: int
    topic: str
    stamp: int
    frame_id: str
    points: np.ndarray | None
    error: str | None = None


def cloud_to_points(msg, intensity_scale: float = 1.0) -> np.ndarray:
    """A deserialised PointCloud2 message -> C-contiguous float32 [N, 4] (x, y, z, intensity).

    Raises ValueError with the reason for a layout that cannot be read.
    """
    fields = {f.name: f for f in msg.fields}
    for axis in ("x", "y", "z"):
        if axis not in fields:
            names = ", ".join(fields) or "none"
            raise ValueError(f"PointCloud2 has no '{axis}' field (fields: {names})")
    intensity = next((fields[n] for n in INTENSITY_NAMES if n in fields), None)
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if height == 0 or width == 0:
        return np.zeros((0, 4), np.float32)
    if point_step <= 0:
        raise ValueError(f"point_step is {point_step}")
    if row_step < width * point_step:
        raise ValueError(f"row_step {row_step} is less than width {width} x point_step {point_step}")
    needed = (height - 1) * row_step + width * point_step
    if data.size < needed:
        raise ValueError(
            f"data has {data.size} bytes, the layout needs {needed} "
            f"(height {height}, width {width}, point_step {point_step}, row_step {row_step})")
    order = ">" if msg.is_bigendian else "<"

    def column(field) -> np.ndarray:
        kind = POINTFIELD_DTYPES.get(int(field.datatype))
        if kind is None:
            raise ValueError(f"field '{field.name}' has unknown datatype {field.datatype}")
        if int(field.count) != 1:
            raise ValueError(f"field '{field.name}' has count {field.count}, expected 1")
        dtype = np.dtype(order + kind)
        if field.offset + dtype.itemsize > point_step:
            raise ValueError(
                f"field '{field.name}' (offset {field.offset}, {dtype.itemsize} bytes) "
                f"overruns point_step {point_step}")
        view = np.ndarray((height, width), dtype, buffer=data, offset=int(field.offset),
                          strides=(row_step, point_step))
        return view.reshape(-1).astype(np.float32)

    xyz = np.stack([column(fields[a]) for a in ("x", "y", "z")], axis=1)
    keep = np.isfinite(xyz).all(axis=1)
    points = np.zeros((int(keep.sum()), 4), np.float32)
    points[:, :3] = xyz[keep]
    if intensity is not None:
        values = column(intensity)[keep] * np.float32(intensity_scale)
        points[:, 3] = np.where(np.isfinite(values), values, np.float32(0))
    return points


# ---------------------------------------------------------------------------------------------
# Reading bags


def bag_kind(path: Path) -> str:
    """'ros1' for a .bag file, 'ros2' for a ROS 2 bag folder, 'db3' or 'mcap' for a lone file."""
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise BagError(f"{path}: a folder but not a ROS 2 bag (no metadata.yaml)")
        return "ros2"
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    suffix = path.suffix.lower()
    if path.name.lower().endswith((".bag", ".bag.active")):  # .active: rosbag record's live file
        return "ros1"
    if suffix in (".db3", ".mcap"):
        # A lone storage file inside an intact bag folder is read through the folder.
        if (path.parent / "metadata.yaml").is_file():
            return "ros2"
        return suffix[1:]
    raise BagError(f"{path}: not a ROS bag (expected a .bag file, a .db3 or .mcap file, "
                   f"or a ROS 2 bag folder)")


def _typestore_for(definitions: dict[str, tuple[str, str]]):
    """A rosbags typestore with each connection's own definitions, {msgtype: (format, text)}."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg

    types = {}
    for msgtype, (fmt, text) in definitions.items():
        if not text:
            continue
        types.update(get_types_from_idl(text) if fmt == "idl" else get_types_from_msg(text, msgtype))
    if not types:  # no definitions in the bag: the standard ones
        return get_typestore(Stores.LATEST)
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store


def _normalize(msgtype: str) -> str:
    """'sensor_msgs/PointCloud2' (ROS 1) -> 'sensor_msgs/msg/PointCloud2'."""
    parts = msgtype.split("/")
    return "/".join([parts[0], "msg", parts[1]]) if len(parts) == 2 else msgtype


def _pick_topic(available: dict[str, str], topic: str | None, path: Path) -> str:
    """The one PointCloud2 topic to read, from {topic: msgtype}."""
    clouds = sorted(t for t, kind in available.items() if _normalize(kind) == POINTCLOUD2_TYPES[0])
    if topic is not None:
        if topic not in available:
            raise BagError(f"{path}: no topic {topic!r} (PointCloud2 topics: {', '.join(clouds) or 'none'})")
        if topic not in clouds:
            raise BagError(f"{path}: topic {topic!r} is {available[topic]}, not sensor_msgs/PointCloud2")
        return topic
    if not clouds:
        raise BagError(f"{path}: no sensor_msgs/PointCloud2 topic "
                       f"(topics: {', '.join(sorted(available)) or 'none'})")
    if len(clouds) > 1:
        raise BagError(f"{path}: several PointCloud2 topics ({', '.join(clouds)}); choose one with --topic")
    return clouds[0]


def raw_messages(path: str | Path, topic: str | None = None) -> Iterator[tuple[str, int, bytes, object]]:
    """(topic, timestamp ns, raw bytes, deserialize) for each PointCloud2 message of one topic.

    Intact bags are read through rosbags' indexed readers, in timestamp order. A bag whose
    index is missing or damaged is read record by record in file order; after its last complete
    message, BagError says where the damage is.
    """
    path = Path(path)
    kind = bag_kind(path)
    from rosbags.highlevel import AnyReader, AnyReaderError

    try:
        with AnyReader([path]) as reader:
            available = {c.topic: c.msgtype for c in reader.connections}
            chosen = _pick_topic(available, topic, path)
            conns = [c for c in reader.connections if c.topic == chosen]
            try:
                for conn, timestamp, raw in reader.messages(connections=conns):
                    yield chosen, timestamp, raw, lambda data, t=conn.msgtype: reader.deserialize(data, t)
            except (AnyReaderError, Exception) as err:  # damage met while reading
                if isinstance(err, BagError):
                    raise
                raise BagError(f"{path}: damaged after the messages read so far: {err}") from None
            return
    except (AnyReaderError, FileNotFoundError, sqlite3.DatabaseError) as err:
        indexed_error = err
    except BagError:
        raise
    except Exception as err:  # rosbags raises its own readers' errors for damaged files too
        indexed_error = err
    if kind == "ros2":  # a ROS 2 folder: scan its storage files when the index read failed
        files = sorted([*path.glob("*.db3"), *path.glob("*.mcap")]) if path.is_dir() else [path]
        if len(files) != 1:
            raise BagError(f"{path}: cannot read it ({indexed_error})") from None
        path, kind = files[0], files[0].suffix[1:].lower()
    scanners = {"ros1": _scan_ros1, "mcap": _scan_mcap, "db3": _scan_db3}
    yield from scanners[kind](path, topic, indexed_error)


def read_clouds(path: str | Path, topic: str | None = None,
                intensity_scale: float = 1.0) -> Iterator[Cloud]:
    """One Cloud per PointCloud2 message of the bag's cloud topic (see the module's doc)."""
    for name, timestamp, raw, deserialize in raw_messages(path, topic):
        try:
            msg = deserialize(raw)
        except Exception as err:  # noqa: BLE001 - one bad message, the rest go on
            yield Cloud(timestamp, name, 0, "", None, f"cannot deserialize: {err}")
            continue
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        try:
            points = cloud_to_points(msg, intensity_scale)
        except ValueError as err:
            yield Cloud(timestamp, name, stamp, msg.header.frame_id, None, str(err))
            continue
        yield Cloud(timestamp, name, stamp, msg.header.frame_id, points)


# ---------------------------------------------------------------------------------------------
# Record-by-record scans of damaged bags (no index needed). Each yields the complete messages
# before the damage, then raises BagError.


class _Short(Exception):
    pass


def _read(stream, size: int) -> bytes:
    data = stream.read(size)
    if len(data) != size:
        raise _Short(f"needed {size} bytes at offset {stream.tell() - len(data)}, found {len(data)}")
    return data


def _read_partial(stream, size: int) -> tuple[bytes, bool]:
    """Up to size bytes and whether they were all there."""
    data = stream.read(size)
    return data, len(data) == size


def _ros1_header(raw: bytes) -> dict[str, bytes]:
    fields, pos = {}, 0
    while pos < len(raw):
        (size,) = struct.unpack_from("<I", raw, pos)
        if pos + 4 + size > len(raw):
            raise _Short("a record header is cut")
        name, _, value = raw[pos + 4:pos + 4 + size].partition(b"=")
        fields[name.decode()] = value
        pos += 4 + size
    return fields


def _ros1_records(stream) -> Iterator[tuple[dict[str, bytes], bytes, bool]]:
    """(header, data, complete) per record; the last may be cut (complete False)."""
    while True:
        head = stream.read(4)
        if not head:
            return
        if len(head) != 4:
            raise _Short(f"a record is cut at offset {stream.tell() - len(head)}")
        header = _ros1_header(_read(stream, struct.unpack("<I", head)[0]))
        data, complete = _read_partial(stream, struct.unpack("<I", _read(stream, 4))[0])
        yield header, data, complete
        if not complete:
            raise _Short(f"a record is cut at offset {stream.tell()}")


def _damage(path: Path, where: str, count: int, indexed_error) -> BagError:
    return BagError(f"{path}: damaged or truncated ({where}); its index could not be used "
                    f"({indexed_error}); the {count} complete message(s) before it were read")


def _decompress(kind: str, data: bytes) -> bytes:
    if kind == "bz2":
        return bz2.decompress(data)
    if kind == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    if kind == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    raise _Short(f"unknown chunk compression {kind!r}")


def _scan_ros1(path: Path, topic, indexed_error):
    connections: dict[int, tuple[str, str, str]] = {}  # conn id -> topic, type, definition
    chosen, store, count = topic, None, 0

    def messages(records):
        nonlocal chosen, store, count
        for header, data, complete in records:
            op = header.get("op", b"\0")[0]
            if op == 0x05:  # chunk: connections and messages inside, maybe compressed
                kind = header.get("compression", b"none").decode()
                if kind == "none":  # a cut chunk still holds the messages before the cut
                    yield from messages(_ros1_records(io.BytesIO(data)))
                elif complete:
                    yield from messages(_ros1_records(io.BytesIO(_decompress(kind, data))))
            elif not complete:
                return
            elif op == 0x07:  # connection: its data is a header with type and definition
                conn = struct.unpack("<I", header["conn"])[0]
                info = _ros1_header(data)
                connections[conn] = (header["topic"].decode(), info["type"].decode(),
                                     info.get("message_definition", b"").decode())
            elif op == 0x02:
                conn = struct.unpack("<I", header["conn"])[0]
                if conn not in connections:
                    continue
                name, msgtype, definition = connections[conn]
                if chosen is None:
                    chosen = _pick_topic({t: k for t, k, _ in connections.values()}, None, path)
                if name != chosen or _normalize(msgtype) != POINTCLOUD2_TYPES[0]:
                    continue
                if store is None:
                    store = _typestore_for({_normalize(msgtype): ("msg", definition)})
                sec, nsec = struct.unpack("<II", header["time"])
                count += 1
                yield name, sec * 1_000_000_000 + nsec, data, \
                    lambda raw, s=store: s.deserialize_ros1(raw, POINTCLOUD2_TYPES[0])

    with path.open("rb") as stream:
        if stream.readline() != b"#ROSBAG V2.0\n":
            raise BagError(f"{path}: not a ROS 1 bag (v2.0 magic missing)")
        try:
            yield from messages(_ros1_records(stream))
        except (_Short, KeyError, struct.error, OSError, ValueError) as err:
            raise _damage(path, str(err), count, indexed_error) from None
    raise _damage(path, "no index at its end", count, indexed_error)


def _mcap_string(rec: io.BytesIO) -> str:
    return _read(rec, struct.unpack("<I", _read(rec, 4))[0]).decode()


def _mcap_records(stream) -> Iterator[tuple[int, bytes, bool]]:
    """(opcode, body, complete) per record; the last may be cut (complete False)."""
    while True:
        op = stream.read(1)
        if not op:
            return
        body, complete = _read_partial(stream, struct.unpack("<Q", _read(stream, 8))[0])
        yield op[0], body, complete
        if not complete:
            raise _Short(f"a record is cut at offset {stream.tell()}")


def _scan_mcap(path: Path, topic, indexed_error):
    from rosbags.typesys import Stores, get_typestore

    schemas: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, tuple[str, int]] = {}
    chosen, store, count, whole = topic, None, 0, False

    def messages(records):
        nonlocal chosen, store, count, whole
        for op, body, complete in records:
            rec = io.BytesIO(body)
            if op == 0x06:  # chunk
                _read(rec, 28)
                kind = _mcap_string(rec)
                size = struct.unpack("<Q", _read(rec, 8))[0]
                if not kind:  # a cut uncompressed chunk still holds the messages before the cut
                    yield from messages(_mcap_records(io.BytesIO(rec.read(size))))
                elif complete:
                    yield from messages(_mcap_records(io.BytesIO(_decompress(kind, _read(rec, size)))))
            elif not complete:
                return
            elif op == 0x02:  # footer: the file is whole (a lone .mcap without metadata.yaml)
                whole = True
                return
            elif op == 0x03:  # schema
                key = struct.unpack("<H", _read(rec, 2))[0]
                name, encoding = _mcap_string(rec), _mcap_string(rec)
                schemas[key] = (name, encoding, _mcap_string(rec))
            elif op == 0x04:  # channel
                key, schema = struct.unpack("<HH", _read(rec, 4))
                channels[key] = (_mcap_string(rec), schema)
            elif op == 0x05:  # message
                channel, _, log_time, _ = struct.unpack("<HIQQ", _read(rec, 22))
                if channel not in channels:
                    continue
                name, schema = channels[channel]
                msgtype, encoding, definition = schemas.get(schema, ("", "", ""))
                if chosen is None:
                    chosen = _pick_topic({t: schemas.get(s, ("",))[0] for t, s in channels.values()},
                                         None, path)
                if name != chosen or _normalize(msgtype) != POINTCLOUD2_TYPES[0]:
                    continue
                if store is None:
                    fmt = "idl" if encoding == "ros2idl" else "msg"
                    store = _typestore_for({msgtype: (fmt, definition)}) if definition \
                        else get_typestore(Stores.LATEST)
                count += 1
                yield name, log_time, rec.read(), \
                    lambda raw, s=store: s.deserialize_cdr(raw, POINTCLOUD2_TYPES[0])

    with path.open("rb") as stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise BagError(f"{path}: not an MCAP file (magic missing)")
        try:
            yield from messages(_mcap_records(stream))
        except (_Short, struct.error, OSError, ValueError, UnicodeDecodeError) as err:
            raise _damage(path, str(err), count, indexed_error) from None
    if not whole:
        raise _damage(path, "no footer at its end", count, indexed_error)


def _scan_db3(path: Path, topic, indexed_error):
    from rosbags.typesys import Stores, get_typestore

    count = 0
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        # A file shorter than its header's page count opens only with this (SQLite's rule).
        db.execute("PRAGMA writable_schema = ON")
        available = dict(db.execute("SELECT name, type FROM topics"))
        chosen = _pick_topic(available, topic, path)
        (topic_id,) = db.execute("SELECT id FROM topics WHERE name = ?", (chosen,)).fetchone()
        definition = None
        try:
            definition = db.execute(
                "SELECT encoding, encoded_message_definition FROM message_definitions "
                "WHERE topic_type = ?", (available[chosen],)).fetchone()
        except sqlite3.DatabaseError:
            pass  # bags before format 8 have no definitions: the standard ones serve
        if definition and definition[1]:
            store = _typestore_for({available[chosen]: (
                "idl" if definition[0] == "ros2idl" else "msg", definition[1])})
        else:
            store = get_typestore(Stores.LATEST)
        # By row id, i.e. in the order written: damage cuts the end, not the middle.
        rows = db.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? ORDER BY id",
                          (topic_id,))
        for timestamp, data in rows:
            count += 1
            yield chosen, timestamp, data, lambda raw: store.deserialize_cdr(raw, POINTCLOUD2_TYPES[0])
    except sqlite3.DatabaseError as err:
        raise _damage(path, f"SQLite: {err}", count, indexed_error) from None


# ---------------------------------------------------------------------------------------------
# Command line: detection over every message of a bag.


def main(argv: Sequence[str] | None = None) -> int:
    import argparse
    import json

    from . import batch_backend

    parser = argparse.ArgumentParser(
        prog="python -m centernet3d.rosbag",
        description="Detect objects in every sensor_msgs/PointCloud2 message of a ROS 1 or "
                    "ROS 2 bag; one <timestamp>.json result per message.")
    parser.add_argument("--bag", required=True, help=".bag file, ROS 2 bag folder, or .db3/.mcap file")
    parser.add_argument("--model", required=True, help="model .safetensors file")
    parser.add_argument("--output", required=True, help="folder for one <timestamp>.json per message")
    parser.add_argument("--topic", help="PointCloud2 topic (needed when the bag has several)")
    parser.add_argument("--device", help="device selector (see `centernet3d devices`)")
    parser.add_argument("--threshold", type=float, help="score threshold (default: the model's)")
    parser.add_argument("--top-k", type=int, help="boxes kept per message (default: the model's)")
    parser.add_argument("--intensity-scale", type=float, default=1.0,
                        help="multiply intensity by this (e.g. 1/255 for 0-255 drivers; the "
                             "KITTI-trained model expects 0-1)")
    parser.add_argument("--backend", choices=batch_backend.BACKENDS, default="auto",
                        help="detection backend: the Python bindings, the CLI, or auto")
    parser.add_argument("--cli", help="centernet3d executable for the cli backend")
    parser.add_argument("--batch", type=int, default=8, help="messages per detection call")
    args = parser.parse_args(argv)

    output = Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    try:
        detector = batch_backend.make_detector(
            args.backend, args.model, device=args.device, score_threshold=args.threshold,
            top_k=args.top_k, cli=args.cli)
    except (batch_backend.BackendError, OSError, ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    done = failed = 0
    pending: list[Cloud] = []

    def flush():
        nonlocal done, failed
        results = detector.detect_many([(str(c.timestamp), c.points) for c in pending])
        for cloud, result in zip(pending, results):
            if "error" in result:
                failed += 1
                print(f"error: {args.bag} message {cloud.timestamp}: {result['error']}", file=sys.stderr)
                continue
            result = {"timestamp": cloud.timestamp, "stamp": cloud.stamp, "topic": cloud.topic,
                      "frame_id": cloud.frame_id, "points": int(len(cloud.points)), **result}
            (output / f"{cloud.timestamp}.json").write_text(json.dumps(result, indent=2) + "\n")
            done += 1
        pending.clear()

    status = 0
    try:
        for cloud in read_clouds(args.bag, args.topic, args.intensity_scale):
            if cloud.error:
                failed += 1
                print(f"error: {args.bag} message {cloud.timestamp}: {cloud.error}", file=sys.stderr)
                continue
            pending.append(cloud)
            if len(pending) >= args.batch:
                flush()
    except BagError as err:
        print(f"error: {err}", file=sys.stderr)
        status = 1
    flush()
    print(f"messages: {done} detected, {failed} failed; results in {output}", file=sys.stderr)
    return 1 if failed or status else 0


if __name__ == "__main__":
    sys.exit(main())
