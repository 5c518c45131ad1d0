"""Reads torch.save checkpoints without PyTorch (numpy only), for tools/convert_checkpoint.py.

Both formats are read: the zip format of torch >= 1.6 (archive/data.pkl + archive/data/<key>)
and the legacy format before it (pickles followed by raw storages). A restricted unpickler
rebuilds tensors from their raw storages; no code from the file is ever run: any class it names
other than the few tensor/storage builders becomes an inert placeholder.

Every failure is a ConversionError whose message starts with the file's name and says what the
file is instead (empty, text, safetensors, truncated zip, random bytes) or where it is damaged,
never a raw pickle or zip message alone.
"""

import collections
import io
import os
import pickle
import struct
import zipfile
import zlib

import numpy as np

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C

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
    """A problem with the input or the output, said in one line for the user (no traceback)."""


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


def _read_zip(path):
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        pickles = [n for n in names if n == "data.pkl" or n.endswith("/data.pkl")]
        if len(pickles) != 1:
            raise ConversionError("no single data.pkl in the zip: not a torch.save file")
        prefix = pickles[0][: -len("data.pkl")]
        big_endian = False
        if prefix + "byteorder" in names:
            big_endian = archive.read(prefix + "byteorder").decode().strip() == "big"

        def load_storage(key, storage):
            entry = prefix + "data/" + key
            if entry not in names:
                raise ConversionError("storage %s is missing from the zip" % entry)
            storage.fill(archive.read(entry), big_endian)

        with archive.open(pickles[0]) as f:
            return RestrictedUnpickler(io.BytesIO(f.read()), load_storage).load()


def _read_legacy(path):
    with open(path, "rb") as f:
        data = f.read()
    stream = io.BytesIO(data)
    plain = RestrictedUnpickler(stream, None)
    if plain.load() != LEGACY_MAGIC:
        raise ConversionError("a pickle, but not a legacy torch.save file (no torch magic number)")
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
            raise ConversionError("truncated storage section")
        (numel,) = struct.unpack("<q" if little else ">q", header)
        itemsize = 2 if storage.type.dtype == "bfloat16" else np.dtype(storage.type.dtype).itemsize
        raw = stream.read(numel * itemsize)
        storage.numel = numel
        storage.fill(raw, big_endian=not little)
    return result


# What a damaged pickle or zip raises from deep inside the standard library: each becomes one
# ConversionError naming the file instead of a traceback or a bare pickle message.
_DAMAGE = (pickle.UnpicklingError, EOFError, ValueError, IndexError, KeyError, TypeError,
           AttributeError, struct.error, zipfile.BadZipFile, zlib.error, UnicodeDecodeError,
           OverflowError, RecursionError, MemoryError, NotImplementedError)


def _looks_like_safetensors(head, size):
    """8-byte little-endian header length, then a JSON object that fits in the file."""
    if len(head) < 10:
        return False
    (length,) = struct.unpack("<Q", head[:8])
    return 2 <= length <= size - 8 and head[8:9] == b"{"


def _text_of(head):
    """The file's start as text if it is UTF-8 without control characters, else None."""
    for cut in range(4):  # the 4 KiB may end inside a multi-byte character
        try:
            text = head[:len(head) - cut].decode("utf-8")
        except UnicodeDecodeError:
            continue
        return text if all(c.isprintable() or c in "\t\r\n\f" for c in text) else None
    return None


def _kind_of(path):
    """'zip', 'legacy', or a ConversionError saying what the file is instead."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(4096)
    if size == 0:
        raise ConversionError("the file is empty (0 bytes): not a checkpoint")
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        if not zipfile.is_zipfile(path):
            raise ConversionError(
                "a zip archive (the torch >= 1.6 format) without its end (no central directory): "
                "the file is truncated at %d bytes; copy or save it again" % size)
        return "zip"
    if _looks_like_safetensors(head, size):
        raise ConversionError(
            "a safetensors file (a converted model?), not a torch.save checkpoint; a model file "
            "needs no conversion: check it with `centernet3d model-info --model FILE`")
    if len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5:  # pickle PROTO 2..5
        return "legacy"
    text = _text_of(head)
    if text is not None:
        first = text.strip().splitlines()
        raise ConversionError("a text file (starting %r), not a torch.save checkpoint"
                              % (first[0][:40] if first else ""))
    raise ConversionError("neither a zip-format (torch >= 1.6) nor a legacy torch.save file "
                          "(it starts with bytes %s)" % head[:8].hex(" "))


def read_checkpoint(path):
    """The unpickled object of a torch.save file: tensors are LazyTensors. Every failure is a
    ConversionError that starts with `path`."""
    try:
        kind = _kind_of(path)
        return _read_zip(path) if kind == "zip" else _read_legacy(path)
    except ConversionError as e:
        raise ConversionError("%s: %s" % (path, e)) from None
    except EOFError:
        raise ConversionError("%s: the checkpoint ends early: the file is truncated" % path) from None
    except _DAMAGE as e:
        what = "zip-format" if zipfile.is_zipfile(path) else "legacy-format"
        raise ConversionError("%s: a damaged %s checkpoint (%s: %s)"
                              % (path, what, type(e).__name__, e)) from None
