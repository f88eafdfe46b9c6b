"""``run.rrd`` from ``run.mcap``: MCAP records in, rerun log calls out, a stretch of file at a time.

The rerun writer process feeds each stretch the recorder has flushed (every stretch ends after a
node's record, on a record boundary); ``mcap_to_rrd`` feeds a whole file. A node's outputs are
logged when its record arrives, with the node's card; the run's resolved pipeline goes to ``run``.
"""

from __future__ import annotations

import contextlib
import io
import json
import struct
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, McapRecord, Message, Metadata
from mcap.stream_reader import StreamReader

from kinehull.artifacts import Record, artifact_type, codec
from kinehull.recording.rerun_log import RerunRecorder, node_card


def _records(data: bytes, first: bool) -> Iterator[McapRecord]:
    reader = StreamReader(io.BytesIO(data), skip_magic=not first)
    try:
        yield from reader.records
    except EndOfFile:  # the stretch ends on a record boundary: nothing is lost
        return


class McapToRerun:
    """Logs the records of consecutive stretches of one MCAP file into ``rrd``.

    An output that cannot be drawn (its type's module is not importable here, or its
    ``log_rerun`` fails) does not stop the rest: it is named in its node's card and in ``problems``.
    """

    def __init__(self, rrd: RerunRecorder) -> None:
        self.rrd = rrd
        self.problems: list[str] = []
        self._first = True
        self._channels: dict[int, dict[str, str]] = {}
        self._pending: dict[tuple[int, int | None], list[Record]] = {}

    def feed(self, data: bytes) -> None:
        """data: the file's next bytes, from where the last stretch ended to a record boundary."""
        for record in _records(data, self._first):
            if isinstance(record, Channel):
                self._channels[record.id] = dict(record.metadata)
            elif isinstance(record, Message):
                envelope, arrays = codec.decode(record.data)
                key = (record.channel_id, envelope["iteration"])
                self._pending.setdefault(key, []).append((envelope["meta"], arrays))
            elif isinstance(record, Metadata) and record.name.startswith("node:"):
                self._node(record.name[5:], {k: json.loads(v) for k, v in record.metadata.items()})
            elif isinstance(record, Metadata) and record.name == "kinehull.run":
                toml = record.metadata.get("pipeline_toml", "")
                self.rrd.write_text("run", f"# {record.metadata.get('pipeline')}\n\n```toml\n{toml}\n```\n")
        self._first = False

    def _node(self, node: str, info: dict) -> None:
        not_drawn = []
        for key in [k for k in self._pending if self._channels[k[0]]["node"] == node]:
            channel, records = self._channels[key[0]], self._pending.pop(key)
            try:
                artifact = artifact_type(channel["artifact"]).from_records(records)
                self.rrd.write_artifact(node, channel["port"], artifact, key[1])
            except Exception as exc:
                not_drawn.append(f"output {channel['port']!r} ({channel['artifact']}): {type(exc).__name__}: {exc}")
        self.problems += [f"node {node!r}: {text}" for text in not_drawn]
        self.rrd.write_text(node, node_card(node, info, not_drawn))


_CUT_SHORT = (McapError, ValueError, struct.error)  # what a file cut by a killed run raises at the cut


def mcap_to_rrd(mcap: Path, rrd: Path) -> list[str]:
    """Write ``rrd`` from a whole (finished or cut-short) ``mcap`` file, with the run's recording id.

    Returns the outputs that could not be drawn (see ``McapToRerun``).
    """
    data = mcap.read_bytes()
    run_id = None
    with contextlib.suppress(*_CUT_SHORT):
        run = next((r for r in _records(data, True) if isinstance(r, Metadata) and r.name == "kinehull.run"), None)
        run_id = run.metadata.get("run_id") if run else None
    recorder = RerunRecorder(rrd, run_id)
    convert = McapToRerun(recorder)
    try:
        convert.feed(data)
    except _CUT_SHORT:
        pass  # the nodes before the cut are logged
    finally:
        recorder.close()
    return convert.problems
