"""The run's recorder: ``run.mcap`` written by a background thread, so that encoding, compressing
and writing a stage's outputs overlaps the next stage's work, and ``run.rrd`` built from it by
the rerun writer process (``rrd_process``). Jobs run in submission order, so a node's metadata
still follows its outputs on disk, and the writer process is told after each node how far the
MCAP is complete, and after each iteration a composite stage records."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from kinehull.artifacts import Artifact
from kinehull.recording import rrd_process
from kinehull.recording.mcap_store import McapRecorder
from kinehull.recording.rrd_process import RrdWriterError


class RecordingError(RuntimeError):
    """Writing the recording failed; names the node and output."""


class RunRecorder:
    """Writes ``run.mcap`` from a worker thread and has ``run.rrd`` written from it; ``close`` finishes both."""

    mcap: McapRecorder

    def __init__(self, out_dir: Path, run_meta: dict[str, str], compression: str = "lz4") -> None:
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._error: BaseException | None = None
        self._record_s: dict[str, float] = {}
        self._modules: set[str] = set()  # defining the recorded artifact types, for the writer process
        self._rrd_error: RrdWriterError | None = None  # kept apart: the MCAP goes on without the .rrd
        self._flushed = 0  # run.mcap is complete up to this byte
        self.warnings: list[str] = []  # from the rerun writer: outputs it could not draw
        self.rrd_pid: int | None = None  # the writer left to finish run.rrd in the background
        self._out_dir = out_dir
        try:
            self.rrd = rrd_process.acquire()
        except OSError as exc:
            raise RecordingError(f"could not start the rerun writer process: {exc}") from exc
        self._thread = threading.Thread(target=self._work, name="kinehull-recorder", daemon=True)
        self._thread.start()
        self._submit(lambda: self._open(out_dir, run_meta, compression))

    def _open(self, out_dir: Path, run_meta: dict[str, str], compression: str) -> None:
        self.mcap = McapRecorder(out_dir / "run.mcap", run_meta, compression)
        self._to_rrd(lambda: self.rrd.open(out_dir / "run.mcap", out_dir / "run.rrd", run_meta["run_id"]))

    def _to_rrd(self, call: Callable[[], None]) -> None:
        if self._rrd_error is None:
            try:
                call()
            except RrdWriterError as exc:
                self._rrd_error = exc

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            if self._error is None:
                try:
                    job()
                except BaseException as exc:  # reported on the main thread at the next call
                    self._error = exc

    def _submit(self, job: Callable[[], None]) -> None:
        if self._error is not None:
            raise RecordingError(str(self._error)) from self._error
        self._jobs.put(job)

    def outputs(self, node: str, outputs: dict[str, Artifact | None], iteration: int | None = None) -> None:
        """Record a node's outputs (or one iteration of a composite stage)."""

        def job() -> None:
            t0 = time.perf_counter()
            for port, art in outputs.items():
                if art is None:
                    continue
                try:
                    self.mcap.write_artifact(node, port, art, iteration)
                except Exception as exc:
                    raise RecordingError(
                        f"recording output {port!r} of node {node!r} failed: {type(exc).__name__}: {exc}"
                    ) from exc
                self._modules.add(type(art).__module__)
            if iteration is not None:  # drawn now, while the stage computes the next one
                self._advance(self.mcap.write_iteration(node, iteration))
            self._record_s[node] = self._record_s.get(node, 0.0) + time.perf_counter() - t0

        self._submit(job)

    def _advance(self, flushed: int) -> None:
        self._flushed = flushed
        self._to_rrd(lambda: self.rrd.advance(flushed, sorted(self._modules)))

    def node(self, node: str, info: dict[str, Any]) -> None:
        """Record a node's metadata after its outputs; ``record_s`` is filled in here."""

        def job() -> None:
            self._advance(self.mcap.write_node(node, {**info, "record_s": self._record_s.get(node, 0.0)}))

        self._submit(job)

    def close(self, status: str) -> dict[str, float]:
        """Drain the queue, finish both files; returns recording seconds per node. Outputs that
        could not be drawn in the ``.rrd`` are left in ``warnings``. When the process finishes
        ``.rrd`` files in the background (``rrd_process.finish_in_background``), this returns once
        ``run.mcap`` is complete, and ``rrd_pid`` names the writer still finishing ``run.rrd``."""
        self._jobs.put(None)
        self._thread.join()
        if not hasattr(self, "mcap"):  # opening failed: nothing to finish
            self.rrd.shutdown()
            raise RecordingError(f"opening the recordings failed: {self._error}") from self._error
        try:
            # The .rrd needs nothing after the last node's record: it is finished beside the MCAP's summary.
            self._to_rrd(lambda: self.rrd.request_close(self._flushed))
            self.mcap.close(status if self._error is None else "failed")
        finally:
            self._finish_rrd()
        if self._error is not None:
            raise RecordingError(str(self._error)) from self._error
        if self._rrd_error is not None:
            raise RecordingError(
                f"{self._rrd_error}; run.mcap is complete, rebuild run.rrd with: kinehull rrd {self._out_dir}"
            ) from self._rrd_error
        return dict(self._record_s)

    def _finish_rrd(self) -> None:
        if self._rrd_error is None and rrd_process.in_background():
            self._to_rrd(self.rrd.detach)
            if self._rrd_error is None:
                self.rrd_pid = self.rrd.pid
                return
        self._to_rrd(lambda: self.warnings.extend(self.rrd.wait_closed()))
        if self._rrd_error is None:
            rrd_process.release(self.rrd)
        else:  # in an unknown state: not for another run
            self.rrd.shutdown()
