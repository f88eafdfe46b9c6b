"""The run's MCAP file: one channel per node output, run and node records as metadata.

Layout:
    metadata ``kinehull.run``        version, started, pipeline TOML, package and plugin versions
    metadata ``node:<name>``         kind, plugin, params, status, wall_s, peak_mb, record_s, outputs, error
    metadata ``kinehull.end``        status of the whole run
    channel ``/<node>/<port>``       the output's records, schema ``kinehull.<ArtifactType>``
    channel ``/<node>/iterations/<port>``  a composite stage's per-iteration outputs

Messages use encoding ``kinehull-record`` (see ``kinehull.artifacts.codec``): raw array bytes with
dtype and shape, no pickle. Each node's metadata is written, and the file flushed, after its
outputs: a reader trusts only the outputs of nodes whose metadata says ``ok``.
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
from mcap.reader import StreamReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from kinehull.artifacts import Artifact, Record, artifact_type, codec

MESSAGE_ENCODING = "kinehull-record"
#: Chunk compression. LZ4 is the default: about half zstd's CPU time per chunk of images (10 vs
#: 18 ms for the 8 images of one 640x480 frame), for files about 1.9x larger; see benchmarks/bench_recording.py.
COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
SCHEMA_ENCODING = "kinehull-artifact"


def output_topic(node: str, port: str, iterations: bool = False) -> str:
    return f"/{node}/iterations/{port}" if iterations else f"/{node}/{port}"


class NotARecordingError(ValueError):
    """A file that is not a kinehull MCAP recording at all (empty, another format)."""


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
        # Metadata records bypass the chunk being filled: finish that chunk first, so that a node's
        # metadata is never on disk before its outputs.
        self._writer.flush()
        self._writer.add_metadata(f"node:{node}", {k: json.dumps(v) for k, v in info.items()})
        self._writer.flush()
        return self._file.tell()

    def close(self, status: str) -> None:
        self._writer.add_metadata("kinehull.end", {"status": status})
        self._writer.finish()
        self._file.close()


@dataclass
class RunRecord:
    """What a run's MCAP holds, as read back (also from a file cut short by a killed process)."""

    run: dict[str, str] = field(default_factory=dict)
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    status: str = "incomplete"
    truncated: bool = False
    channels: dict[str, dict[str, str]] = field(default_factory=dict)
    _records: dict[str, list[tuple[int | None, Record]]] = field(default_factory=dict)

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
        its = sorted({i for i, _ in self._records.get(topic, []) if i is not None})
        return [self._decode(topic, i) for i in its]

    def _decode(self, topic: str, iteration: int | None) -> Artifact:
        if topic not in self._records:
            raise KeyError(f"no channel {topic} in this recording")
        records = [r for i, r in self._records[topic] if i == iteration]
        return artifact_type(self.channels[topic]["artifact"]).from_records(records)

    def payloads(self, topic: str) -> list[bytearray]:
        """The encoded records of a channel, for bit-exact comparisons."""
        return [codec.encode(m, a) for _, (m, a) in self._records.get(topic, [])]


def read_run(path: Path) -> RunRecord:
    """Read a run's MCAP by streaming it, so a file without summary (killed run) still reads."""
    out = RunRecord()
    topics: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    continue
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                    out.channels[record.topic] = dict(record.metadata)
                elif isinstance(record, Message):
                    envelope, arrays = codec.decode(record.data)
                    out._records.setdefault(topics[record.channel_id], []).append(
                        (envelope["iteration"], (envelope["meta"], arrays))
                    )
                elif isinstance(record, Metadata):
                    if record.name == "kinehull.run":
                        out.run = dict(record.metadata)
                    elif record.name == "kinehull.end":
                        out.status = record.metadata.get("status", "unknown")
                    elif record.name.startswith("node:"):
                        out.nodes[record.name[5:]] = {k: json.loads(v) for k, v in record.metadata.items()}
        except (McapError, EOFError, ValueError, OSError, struct.error) as exc:  # a cut-short file ends mid-record
            out.truncated = True
            out.run.setdefault("read_error", str(exc))
    return out


def iter_outputs(rec: RunRecord) -> Iterator[tuple[str, str, str]]:
    """``(node, port, artifact type)`` of every recorded output channel."""
    for topic, meta in rec.channels.items():
        if "/iterations/" not in topic:
            yield meta["node"], meta["port"], meta["artifact"]
