"""Binary encoding of artifact records: a JSON header plus raw array bytes.

A record is ``(meta, arrays)``: ``meta`` a JSON-able dict, ``arrays`` named numpy arrays. The bytes
are ``b"KHA1"``, a little-endian u32 header length, the UTF-8 JSON header (meta, and per array its
name, dtype, shape, offset), then the arrays' raw bytes, each 8-byte aligned. Decoding never runs
code from the file: object dtypes are refused both ways.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Sequence
from typing import Any, overload

import numpy as np

MAGIC = b"KHA1"
Record = tuple[dict[str, Any], dict[str, np.ndarray]]


class CodecError(ValueError):
    """Bytes that are not a kinehull record, or an array that cannot be stored."""


def _pad(n: int) -> int:
    return (-n) % 8


def encode(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> bytearray:
    """Record -> bytes (a bytearray: no second copy of a frame's images). Arrays keep dtype and shape exactly."""
    entries, offset = [], 0
    contiguous = []
    for name, value in arrays.items():
        arr = np.asarray(value)
        arr = arr if arr.flags.c_contiguous else arr.copy()
        if arr.dtype.hasobject:
            raise CodecError(f"array {name!r} has object dtype; only plain numeric arrays are stored")
        entries.append({"name": name, "dtype": arr.dtype.str, "shape": list(arr.shape), "offset": offset})
        contiguous.append((offset, arr))
        offset += arr.nbytes + _pad(arr.nbytes)
    header = json.dumps({"meta": meta, "arrays": entries}, separators=(",", ":")).encode()
    header += b" " * _pad(len(header) + 8)
    # One buffer, each array copied into it once: recording large images is copy-bound.
    start = 8 + len(header)
    out = bytearray(start + offset)
    out[:8] = MAGIC + struct.pack("<I", len(header))
    out[8:start] = header
    buf = np.frombuffer(out, dtype=np.uint8)
    for at, arr in contiguous:
        buf[start + at : start + at + arr.nbytes] = arr.reshape(-1).view(np.uint8)
    return out


def _header(data: memoryview) -> tuple[dict[str, Any], int]:
    if bytes(data[:4]) != MAGIC:
        raise CodecError("not a kinehull record (bad magic)")
    (hlen,) = struct.unpack("<I", data[4:8])
    return json.loads(bytes(data[8 : 8 + hlen])), 8 + hlen


def decode_meta(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """bytes -> the record's meta only (its arrays are not touched)."""
    return _header(memoryview(data))[0]["meta"]


def decode(data: bytes | bytearray | memoryview) -> Record:
    """bytes -> record. Arrays are read-only views into ``data``."""
    data = memoryview(data)
    header, start = _header(data)
    body = data[start:]
    arrays = {}
    for e in header["arrays"]:
        dtype = np.dtype(e["dtype"])
        if dtype.hasobject:
            raise CodecError(f"array {e['name']!r} declares an object dtype; refused")
        count = int(np.prod(e["shape"], dtype=np.int64))
        arrays[e["name"]] = np.frombuffer(body, dtype=dtype, count=count, offset=e["offset"]).reshape(e["shape"])
    return header["meta"], arrays


class LazyRecords(Sequence[Record]):
    """Records decoded when indexed, their metas known up front: an artifact rebuilt from these
    reads its large arrays only when it needs them.

    metas: one per record; load(i): record i (its meta and arrays).
    """

    def __init__(self, metas: list[dict[str, Any]], load: Callable[[int], Record]) -> None:
        self.metas = metas
        self._load = load

    def __len__(self) -> int:
        return len(self.metas)

    @overload
    def __getitem__(self, i: int) -> Record: ...

    @overload
    def __getitem__(self, i: slice) -> list[Record]: ...

    def __getitem__(self, i: int | slice) -> Record | list[Record]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if not -len(self) <= i < len(self):
            raise IndexError(f"record {i} of {len(self)}")
        return self._load(i % len(self))


def metas(records: Sequence[Record]) -> list[dict[str, Any]]:
    """The metas of ``records``, without decoding the arrays of lazy ones."""
    return records.metas if isinstance(records, LazyRecords) else [m for m, _ in records]
