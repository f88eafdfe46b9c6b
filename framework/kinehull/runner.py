"""Runs a validated pipeline in dependency order, recording every output to MCAP and rerun."""

from __future__ import annotations

import json
import platform
import time
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from kinehull.artifacts import Artifact, Metrics
from kinehull.errors import InputError
from kinehull.executor import Executor, SequentialExecutor
from kinehull.metrics_files import write_metrics_files
from kinehull.pipeline import Node, Pipeline
from kinehull.progress import Progress
from kinehull.recording.writer import RecordingError, RunRecorder
from kinehull.registry import Registry, package_versions
from kinehull.rundir import claim_run_dir
from kinehull.stage import Context, Slot, Stage, StageError
from kinehull.threads import run_limits


def explains_itself(exc: BaseException) -> bool:
    """Whether a stage's exception explains a problem of the input or the data (its message is
    enough), as opposed to an unexpected error whose traceback a developer needs."""
    return isinstance(exc, StageError | InputError | ValidationError | FileNotFoundError | PermissionError)


class RunError(RuntimeError):
    """A stage failed; names the node and plugin. The recording up to the failure stays readable."""

    def __init__(self, node: Node, exc: BaseException) -> None:
        self.node = node.name
        self.plugin = node.stage.key()
        super().__init__(f"{node.label} failed: {type(exc).__name__}: {exc}")


@dataclass
class NodeResult:
    status: str
    wall_s: float = 0.0
    peak_mb: float = 0.0
    record_s: float = 0.0
    outputs: dict[str, Artifact | None] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    summaries: dict[str, str | None] = field(default_factory=dict)


@dataclass
class RunResult:
    out_dir: Path
    nodes: dict[str, NodeResult]

    def output(self, node: str, port: str) -> Artifact | None:
        return self.nodes[node].outputs[port]


def _reset_peak_memory() -> None:
    try:  # Linux: "5" resets the peak resident set size (VmHWM) of this process
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _peak_memory_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_pipeline(
    pipeline: Pipeline,
    out_dir: Path,
    registry: Registry,
    executor: Executor | None = None,
    preloaded: dict[str, dict[str, Artifact | None]] | None = None,
    progress: Callable[[str, str, int, int], None] | None = None,
    log: Callable[[str], None] = print,
    replayed_from: str | None = None,
    compression: str = "lz4",
) -> RunResult:
    """Run every node (those in ``preloaded`` are taken as given and only re-recorded).

    compression: the MCAP chunk compression, ``lz4`` (fast), ``zstd`` (smaller) or ``none``.

    Raises RunError when a stage fails, KeyboardInterrupt is passed on; both after closing the
    recordings with what finished.
    """
    out_dir = Path(out_dir)
    with claim_run_dir(out_dir, log) as rundir:
        recorder = RunRecorder(rundir.path, _start(pipeline, registry, rundir.path, replayed_from), compression)
        session = _Session(
            pipeline,
            registry,
            rundir.path,
            recorder,
            executor or SequentialExecutor(),
            progress or Progress(),
            log,
            preloaded or {},
            replayed_from,
        )
        with run_limits():  # one core stays free for the recorders
            session.run_all()
    return RunResult(out_dir, session.results)


@dataclass
class _Session:
    """One run in progress: its recorder and the results of the nodes done so far."""

    pipeline: Pipeline
    registry: Registry
    target: Path
    recorder: RunRecorder
    executor: Executor
    progress: Callable[[str, str, int, int], None]
    log: Callable[[str], None]
    preloaded: dict[str, dict[str, Artifact | None]]
    replayed_from: str | None
    results: dict[str, NodeResult] = field(default_factory=dict)
    metrics: dict[str, dict[str, Metrics]] = field(default_factory=dict)

    def run_all(self) -> None:
        """Every node in order; the recordings are closed with what finished, whatever happens."""
        status = "ok"
        try:
            for name in self.pipeline.order:
                self.run_node(name)
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        except (RunError, RecordingError):
            status = "failed"
            raise
        finally:
            self.close(status)

    def run_node(self, name: str) -> None:
        node = self.pipeline.nodes[name]
        inputs = {port: self.results[src].outputs[out] for port, (src, out) in node.inputs.items()}
        if name in self.preloaded:
            outputs = self.preloaded[name]
            result = NodeResult("replayed", outputs=outputs, summaries=_summaries(outputs))
            self.log(f"{node.label}: loaded from {self.replayed_from}")
        else:
            self.log(f"{node.label}: running")
            ctx = Context(
                name,
                self.target / "artifacts",
                self.executor.map,
                self.progress,
                self.record_iteration,
                self.make_stage,
                self.pipeline.info.seed,
                {port: f"{src}.{out}" for port, (src, out) in node.inputs.items()},
            )
            result = _run_stage(node, ctx, inputs, self.executor, self.recorder)
            self.log(f"  done in {result.wall_s:.2f} s (peak {result.peak_mb:.0f} MB)")
        self.recorder.outputs(name, result.outputs)
        self.recorder.node(name, _node_info(node, result, result.summaries))
        self.results[name] = result
        for port, text in result.summaries.items():
            self.log(f"  {port}: {text}")
        self.write_metrics(name, result.outputs)

    def write_metrics(self, name: str, outputs: dict[str, Artifact | None]) -> None:
        """Every evaluator's figures, as files too (rewritten after each node that has some, so a
        run that fails later keeps them)."""
        found = {port: art for port, art in outputs.items() if isinstance(art, Metrics)}
        if found:
            self.metrics[name] = found
            write_metrics_files(self.target / "artifacts", self.metrics)

    def record_iteration(self, node: str, iteration: int, outputs: dict[str, Artifact | None]) -> None:
        self.recorder.outputs(node, dict(outputs), iteration)

    def make_stage(self, kind: str, slot: Slot) -> Stage:
        stage = self.registry.get(kind, slot.plugin)
        return stage(stage.Params.model_validate(slot.params))

    def close(self, status: str) -> None:
        for name, seconds in self.recorder.close(status).items():
            if name in self.results:
                self.results[name].record_s = seconds
        for text in self.recorder.warnings:
            self.log(f"warning: run.rrd: {text}")
        if self.recorder.rrd_pid is not None:
            self.log(f"run.rrd: being finished by the rerun writer (pid {self.recorder.rrd_pid}); view waits for it")


def _start(pipeline: Pipeline, registry: Registry, target: Path, replayed_from: str | None) -> dict[str, str]:
    """Write the resolved ``pipeline.toml`` into ``target``; returns the run's record."""
    toml_text = pipeline.to_toml()
    (target / "pipeline.toml").write_text(toml_text)
    return {
        "run_id": str(uuid.uuid4()),
        "pipeline": pipeline.info.name,
        "pipeline_toml": toml_text,
        "started": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": json.dumps(package_versions()),
        "plugins": json.dumps(registry.distributions()),
        "replayed_from": replayed_from or "",
    }


def _run_stage(
    node: Node, ctx: Context, inputs: dict[str, Any], executor: Executor, recorder: RunRecorder
) -> NodeResult:
    stage = node.stage(node.params)
    _reset_peak_memory()
    t0 = time.perf_counter()
    try:
        for port in node.stage.missing_inputs(inputs):
            src, out = node.inputs[port]
            raise ValueError(f"input {port!r} is required, but {src}.{out} (an optional output) is empty")
        outputs = stage.run(ctx, **inputs)
        node.stage.check_outputs(outputs)
        for art in outputs.values():
            if art is not None:
                art.prepare(executor.map)
        summaries = _summaries(outputs)
        for port, art in outputs.items():
            if art is not None:
                ctx.warnings += [f"output {port!r}: {text}" for text in art.check()]
    except BaseException as exc:
        wall = time.perf_counter() - t0
        interrupted = isinstance(exc, KeyboardInterrupt)
        recorder.node(
            node.name,
            {
                "kind": node.stage.kind,
                "plugin": node.stage.name,
                "params": node.params.model_dump(mode="json"),
                "status": "interrupted" if interrupted else "failed",
                "wall_s": wall,
                "error": f"{type(exc).__name__}: {exc}",
                **({} if explains_itself(exc) else {"traceback": "".join(traceback.format_exception(exc))}),
            },
        )
        if interrupted:
            raise
        raise RunError(node, exc) from exc
    return NodeResult(
        "ok", time.perf_counter() - t0, _peak_memory_mb(), outputs=outputs, warnings=ctx.warnings, summaries=summaries
    )


def _summaries(outputs: dict[str, Artifact | None]) -> dict[str, str | None]:
    return {port: None if art is None else art.summary() for port, art in outputs.items()}


def _node_info(node: Node, result: NodeResult, summaries: dict[str, str | None]) -> dict[str, Any]:
    return {
        "kind": node.stage.kind,
        "plugin": node.stage.name,
        "params": node.params.model_dump(mode="json"),
        "inputs": {p: f"{s}.{o}" for p, (s, o) in node.inputs.items()},
        "status": result.status,
        "wall_s": result.wall_s,
        "peak_mb": result.peak_mb,
        "outputs": summaries,
        "warnings": result.warnings,
    }
