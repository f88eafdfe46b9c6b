"""The run's MCAP file: one channel per node output, run and node records as metadata.

Layout:
    metadata ``kinehull.run``        version, started, pipeline TOML, package and plugin versions
    metadata ``node:<name>``         kind, plugin, params, status, wall_s, peak_mb, record_s, outputs, error
    metadata ``iteration:<node>``    ``iteration``: that iteration's outputs are all written (composite stages)
    metadata ``kinehull.end``        status of the whole run
    channel ``/<node>/<port>``       the output's records, schema ``kinehull.<ArtifactType>``
    channel ``/<node>/iterations/<port>``  a composite stage's per-iteration outputs

Messages use encoding ``kinehull-record`` (see ``kinehull.artifacts.codec``): raw array bytes with
dtype and shape, no pickle. Each node's metadata is written, and the file flushed, after its
outputs: a reader trusts only the outputs of nodes whose metadata says ``ok``. A sequence read from
files is recorded as references to them (``kinehull.artifacts.view_files``), not as pixels.

Reading (``read_run``) walks the file once and keeps where each message is
(``recording.mcap_index``); an output's records are decoded when it is asked for.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, cast

from mcap.exceptions import McapError
from mcap.records import Channel, Metadata
from mcap.writer import CompressionType, Writer

from kinehull.artifacts import Artifact, artifact_type, codec
from kinehull.recording.mcap_index import CutShortError, McapFile, MessageRef, NotARecordingError

__all__ = ["McapRecorder", "NotARecordingError", "RunRecord", "iter_outputs", "output_topic", "read_run"]

MESSAGE_ENCODING = "kinehull-record"
#: Chunk compression. LZ4 is the default: about half zstd's CPU time per chunk of images (10 vs
#: 18 ms for the 8 images of one 640x480 frame), for files about 1.9x larger; see benchmarks/bench_recording.py.
COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
SCHEMA_ENCODING = "kinehull-artifact"


def output_topic(node: str, port: str, iterations: bool = False) -> str:
    return f"/{node}/iterations/{port}" if iterations else f"/{node}/{port}"


class McapRecorder:
    """Writes artifacts and run/node records into ``path``, flushing after every node."""

    def __init__(self, path: Path, run_meta: dict[str, str], compression: str = "lz4") -> None:
        if compression not in COMPRESSION:
            raise ValueError(f"unknown MCAP compression {compression!r} (known: {', '.join(COMPRESSION)})")
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=COMPRESSION[compression])
        self._writer.start(profile="kinehull", library="kinehull")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self._writer.add_metadata("kinehull.run", run_meta)
        self._writer.flush()

    def _channel(self, topic: str, artifact: Artifact, meta: dict[str, str]) -> int:
        if topic not in self._channels:
            name = artifact.type_name
            if name not in self._schemas:
                doc = {
                    "artifact": name,
                    "doc": (type(artifact).__doc__ or "").strip(),
                    "record": "see kinehull.artifacts.codec",
                }
                self._schemas[name] = self._writer.register_schema(
                    name=f"kinehull.{name}", encoding=SCHEMA_ENCODING, data=json.dumps(doc).encode()
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic,
                message_encoding=MESSAGE_ENCODING,
                schema_id=self._schemas[name],
                metadata={"artifact": name, **meta},
            )
        return self._channels[topic]

    def write_artifact(self, node: str, port: str, artifact: Artifact, iteration: int | None = None) -> None:
        """Write every record of ``artifact`` on the output's channel."""
        topic = output_topic(node, port, iteration is not None)
        channel = self._channel(topic, artifact, {"node": node, "port": port})
        for index, (meta, arrays) in enumerate(artifact.to_records()):
            envelope = {"record": index, "iteration": iteration, "meta": meta}
            # mcap only writes the buffer into its chunk, so the bytearray goes in without a copy.
            data = cast(bytes, codec.encode(envelope, arrays))
            now = time.time_ns()
            self._writer.add_message(channel, log_time=now, data=data, publish_time=now, sequence=self._seq)
            self._seq += 1

    def write_node(self, node: str, info: dict[str, Any]) -> int:
        """Write a node's record after its outputs; returns the file's size, which now ends on a
        record boundary (a reader may take everything up to it)."""
        return self._mark(f"node:{node}", {k: json.dumps(v) for k, v in info.items()})

    def write_iteration(self, node: str, iteration: int) -> int:
        """Mark iteration ``iteration`` of composite ``node`` complete, after its outputs; returns
        the file's size, as ``write_node``."""
        return self._mark(f"iteration:{node}", {"iteration": str(iteration)})

    def _mark(self, name: str, meta: dict[str, str]) -> int:
        # Metadata records bypass the chunk being filled: finish that chunk first, so that a mark
        # is never on disk before the outputs it vouches for.
        self._writer.flush()
        self._writer.add_metadata(name, meta)
        self._writer.flush()
        return self._file.tell()

    def close(self, status: str) -> None:
        self._writer.add_metadata("kinehull.end", {"status": status})
        self._writer.finish()
        self._file.close()


@dataclass
class RunRecord:
    """What a run's MCAP holds, as read back (also from a file cut short by a killed process).

    Holds the run and node records and, per channel, where its messages are: an output's records
    are read from the file when it is asked for, and a large one (a sequence's views) only as far
    as its artifact reads them.
    """

    run: dict[str, str] = field(default_factory=dict)
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    status: str = "incomplete"
    truncated: bool = False
    channels: dict[str, dict[str, str]] = field(default_factory=dict)
    _refs: dict[str, list[MessageRef]] = field(default_factory=dict)
    _file: McapFile | None = None

    def output(self, node: str, port: str) -> Artifact:
        """The artifact recorded for ``node.port`` (only from nodes that finished)."""
        info = self.nodes.get(node)
        if info is None or info.get("status") not in ("ok", "replayed"):
            state = "did not run" if info is None else f"has status {info.get('status')!r}"
            raise KeyError(f"node {node!r} {state} in this recording: its outputs are not available")
        if info.get("outputs", {}).get(port) is None and port in info.get("outputs", {}):
            raise KeyError(f"node {node!r} output {port!r} was empty (None)")
        return self._decode(output_topic(node, port), None)

    def iterations(self, node: str, port: str) -> list[Artifact]:
        topic = output_topic(node, port, True)
        its = sorted(
            {r.envelope["iteration"] for r in self._refs.get(topic, []) if r.envelope["iteration"] is not None}
        )
        return [self._decode(topic, i) for i in its]

    def _decode(self, topic: str, iteration: int | None) -> Artifact:
        if topic not in self._refs:
            raise KeyError(f"no channel {topic} in this recording")
        refs = [r for r in self._refs[topic] if r.envelope["iteration"] == iteration]
        return artifact_type(self.channels[topic]["artifact"]).from_records(lazy_records(self._file, refs))

    def payloads(self, topic: str) -> list[bytearray]:
        """The encoded records of a channel, for bit-exact comparisons (all in memory: for tests)."""
        return [codec.encode(*r) for r in lazy_records(self._file, self._refs.get(topic, []))]


@dataclass(frozen=True)
class _ReadRef:
    """Record i of ``refs`` from ``file`` (picklable, for process executors)."""

    file: McapFile | None
    refs: list[MessageRef]

    def __call__(self, i: int) -> codec.Record:
        assert self.file is not None
        return self.file.record(self.refs[i])


def lazy_records(file: McapFile | None, refs: list[MessageRef]) -> codec.LazyRecords:
    """The records of ``refs``, read from ``file`` when indexed."""
    return codec.LazyRecords([r.envelope["meta"] for r in refs], _ReadRef(file, refs))


def read_run(path: Path) -> RunRecord:
    """Read a run's MCAP by walking it, so a file without summary (killed run) still reads.

    Raises NotARecordingError when ``path`` is no kinehull recording at all (empty, random bytes).
    """
    out = RunRecord(_file=McapFile(path))
    assert out._file is not None
    topics: dict[int, str] = {}
    try:
        for _, item in out._file.scan():
            if isinstance(item, Channel):
                topics[item.id] = item.topic
                out.channels[item.topic] = dict(item.metadata)
            elif isinstance(item, MessageRef) and item.channel_id in topics:  # else damaged: no channel
                out._refs.setdefault(topics[item.channel_id], []).append(item)
            elif isinstance(item, Metadata):
                if item.name == "kinehull.run":
                    out.run = dict(item.metadata)
                elif item.name == "kinehull.end":
                    out.status = item.metadata.get("status", "unknown")
                elif item.name.startswith("node:"):
                    out.nodes[item.name[5:]] = {k: json.loads(v) for k, v in item.metadata.items()}
    except NotARecordingError:
        raise
    except (CutShortError, McapError, ValueError, OSError, struct.error) as exc:  # a cut-short file ends mid-record
        out.truncated = True
        out.run.setdefault("read_error", str(exc))
    return out


def iter_outputs(rec: RunRecord) -> Iterator[tuple[str, str, str]]:
    """``(node, port, artifact type)`` of every recorded output channel."""
    for topic, meta in rec.channels.items():
        if "/iterations/" not in topic:
            yield meta["node"], meta["port"], meta["artifact"]
