"""Walking a run's MCAP file without holding its messages: records in file order, each message as
a reference (where its bytes are, and its envelope) that is read back only when asked for.

A reader of a finished, a cut-short (killed run) or a growing file (the rerun writer process reads
behind the recorder) walks the top-level records from a byte position up to an end; a chunk is
decompressed to find its messages, and the last ones (up to 64 MB) are kept for reading back.
"""

from __future__ import annotations

import io
import os
import struct
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Metadata

from kinehull.artifacts import Record, codec

MAGIC = b"\x89MCAP0\r\n"
PROFILE = "kinehull"
KEEP_BYTES = 64 << 20  # decompressed chunks kept for reading back


class NotARecordingError(ValueError):
    """The file is not a kinehull recording at all (empty, not MCAP, or another program's MCAP)."""


class CutShortError(ValueError):
    """The file ends inside a record: a run killed while writing it."""


@dataclass(frozen=True)
class MessageRef:
    """A message's bytes: ``data[start:end]`` of the decompressed chunk at file offset ``chunk``
    (or of the file itself when ``chunk`` is -1); ``envelope`` is its record's envelope (record
    index, iteration, meta)."""

    channel_id: int
    chunk: int
    start: int
    end: int
    envelope: dict[str, Any]


def _decompress(body: memoryview) -> memoryview:
    """A chunk record's content -> its records' bytes."""
    (size,) = struct.unpack_from("<Q", body, 16)
    (clen,) = struct.unpack_from("<I", body, 28)
    compression = bytes(body[32 : 32 + clen]).decode()
    (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
    data = body[40 + clen : 40 + clen + dlen]
    if compression == "lz4":
        import lz4.frame

        return memoryview(lz4.frame.decompress(data))
    if compression == "zstd":
        import zstandard

        return memoryview(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression:
        raise ValueError(f"unknown chunk compression {compression!r}")
    return data


def _stream(content: memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(content))


class McapFile:
    """One MCAP file, walked (``scan``) and read back by reference (``record``); picklable (the
    open file and the kept chunk are not pickled) and safe to read from several threads."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._file: BinaryIO | None = None
        self._kept: OrderedDict[int, memoryview] = OrderedDict()  # decompressed chunks, newest last

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"])  # type: ignore[misc]

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None

    def open(self) -> None:
        """Open the file now (else on the first read): reads then go through the descriptor."""
        with self._lock:
            self._open()

    def _open(self) -> BinaryIO:
        if self._file is None:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        return self._file

    def _read(self, at: int, n: int) -> memoryview:
        f = self._open()
        f.seek(at)
        data = f.read(n)
        if len(data) != n:
            raise CutShortError(f"{self.path}: ends at byte {at + len(data)}, inside a record")
        return memoryview(data)

    def _chunk(self, at: int, length: int | None = None) -> memoryview:
        """The decompressed records of the chunk at file offset ``at``. The last chunks read are
        kept, up to KEEP_BYTES: a node's outputs are read back right after they were walked."""
        if at in self._kept:
            self._kept.move_to_end(at)
            return self._kept[at]
        if length is None:
            (length,) = struct.unpack("<Q", self._read(at + 1, 8))
        try:
            records = _decompress(self._read(at + 9, length))
        except (RuntimeError, UnicodeDecodeError, struct.error, MemoryError) as exc:  # lz4/zstd say RuntimeError
            raise CutShortError(
                f"{self.path}: damaged at byte {at} (a chunk that does not decompress: {exc})"
            ) from None
        self._kept[at] = records
        kept = sum(len(c) for c in self._kept.values())
        while kept > KEEP_BYTES and len(self._kept) > 1:
            kept -= len(self._kept.popitem(last=False)[1])
        return records

    def record(self, ref: MessageRef) -> Record:
        """The record a message holds; its arrays are read-only views of the chunk's bytes."""
        with self._lock:
            data = self._read(ref.start, ref.end - ref.start) if ref.chunk < 0 else self._chunk(ref.chunk)
        envelope, arrays = codec.decode(data if ref.chunk < 0 else data[ref.start : ref.end])
        return envelope["meta"], arrays

    def scan(self, start: int = 0, end: int | None = None) -> Iterator[tuple[int, Any]]:
        """``(end of the top-level record, item)`` from byte ``start`` (0 or a record boundary) to
        ``end`` (default: the file's size), where an item is a ``Header``, ``Channel``,
        ``Metadata``, ``MessageRef``, or None once after each top-level record; stops at the
        summary section.

        Raises NotARecordingError (at byte 0: no MCAP magic, or another profile) and CutShortError
        (the file ends inside a record, or, read to its end, without a summary)."""
        with self._lock:
            size = os.fstat(self._open().fileno()).st_size
        whole, end = end is None, size if end is None else min(end, size)
        pos = start
        if start == 0:
            magic = self._locked_read(0, min(8, size))
            if bytes(magic) != MAGIC:
                what = "an empty file" if size == 0 else "no MCAP magic at its start"
                raise NotARecordingError(f"{self.path}: not a kinehull recording ({what})")
            pos = 8
        while pos < end:
            if end - pos < 9:
                raise CutShortError(f"{self.path}: ends at byte {end}, inside a record header")
            opcode, length = struct.unpack("<BQ", self._locked_read(pos, 9))
            if pos == 8 and opcode != Opcode.HEADER:
                raise NotARecordingError(f"{self.path}: not a kinehull recording (no MCAP header record)")
            if length > end - pos - 9:
                raise CutShortError(f"{self.path}: a record at byte {pos} runs past the end ({end})")
            if opcode == Opcode.DATA_END or opcode == Opcode.FOOTER:
                return
            at, pos = pos, pos + 9 + length
            if opcode == Opcode.CHUNK:
                with self._lock:
                    records = self._chunk(at, length)
                yield from ((pos, item) for item in self._items(records, at))
            elif opcode in (Opcode.HEADER, Opcode.CHANNEL, Opcode.METADATA, Opcode.MESSAGE):
                content = self._locked_read(at + 9, length)
                yield from ((pos, item) for item in self._items_of(opcode, content, at + 9, -1))
            yield pos, None  # the record's end, also after one that holds nothing for us
        if whole:
            raise CutShortError(f"{self.path}: ends at byte {end} without its summary (the run was killed)")

    def _locked_read(self, at: int, n: int) -> memoryview:
        with self._lock:
            return self._read(at, n)

    def _items(self, records: memoryview, chunk: int) -> Iterator[Any]:
        p = 0
        while p < len(records):
            opcode, length = struct.unpack_from("<BQ", records, p)
            yield from self._items_of(opcode, records[p + 9 : p + 9 + length], p + 9, chunk)
            p += 9 + length

    def _items_of(self, opcode: int, content: memoryview, at: int, chunk: int) -> Iterator[Any]:
        """``content`` of one record found at ``at`` (in the chunk's records, or the file)."""
        if opcode == Opcode.MESSAGE:
            (channel_id,) = struct.unpack_from("<H", content, 0)
            start = at + 22  # channel id, sequence, log time, publish time
            yield MessageRef(channel_id, chunk, start, at + len(content), codec.decode_meta(content[22:]))
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(_stream(content))
        elif opcode == Opcode.METADATA:
            yield Metadata.read(_stream(content))
        elif opcode == Opcode.HEADER:
            header = Header.read(_stream(content))
            if header.profile != PROFILE:
                raise NotARecordingError(
                    f"{self.path}: not a kinehull recording (an MCAP file of profile {header.profile!r})"
                )
            yield header
