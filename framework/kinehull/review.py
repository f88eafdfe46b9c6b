"""Reading a run directory back: the review table, and replay from any node."""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kinehull.artifacts import Artifact, Metrics, MultiViewSequence, SourceFileError
from kinehull.executor import Executor
from kinehull.pipeline import PipelineError, apply_overrides, build_pipeline
from kinehull.recording.mcap_store import NotARecordingError, RunRecord, read_run
from kinehull.registry import Registry
from kinehull.runner import RunResult, run_pipeline


class ReviewError(ValueError):
    """The run directory is missing or unreadable; names the file."""


def open_run(run_dir: Path) -> RunRecord:
    path = Path(run_dir) / "run.mcap"
    if not path.is_file():
        raise ReviewError(f"{path}: no recording here (is {run_dir} a kinehull run directory?)")
    try:
        return read_run(path)
    except NotARecordingError as exc:
        raise ReviewError(str(exc)) from None


def _short_params(params: dict[str, Any], limit: int = 48) -> str:
    text = ", ".join(f"{k}={v}" for k, v in params.items() if not isinstance(v, dict | list))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"noise": {"sigma": 1}}`` -> ``{"noise.sigma": 1}``: nested tables (slots, noise...) as the
    dotted names ``--set`` uses."""
    out: dict[str, Any] = {}
    for k, v in params.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def review_data(run_dir: Path) -> dict[str, Any]:
    """The review of a run as plain data (what ``kinehull review --json`` prints): the run's record,
    one entry per node (variant, every parameter, status, time, memory, outputs, warnings) and the
    scalar metrics of every metrics output, keyed ``node.port``."""
    rec = open_run(run_dir)
    nodes = [
        {
            "node": name,
            "kind": info.get("kind"),
            "plugin": info.get("plugin"),
            "params": info.get("params", {}),
            "inputs": info.get("inputs", {}),
            "status": info.get("status", "?"),
            "wall_s": info.get("wall_s", 0.0),
            "peak_mb": info.get("peak_mb", 0.0),
            "outputs": info.get("outputs") or {},
            "error": info.get("error"),
            "warnings": info.get("warnings", []),
        }
        for name, info in rec.nodes.items()
    ]
    metrics = metrics_of(rec)
    run = {k: rec.run.get(k) for k in ("run_id", "pipeline", "started", "replayed_from", "read_error")}
    return {
        "run_dir": str(run_dir),
        **run,
        "status": rec.status,
        "truncated": rec.truncated,
        "nodes": nodes,
        "metrics": metrics,
    }


def review_text(run_dir: Path, full: bool = False) -> str:
    """The review table of a run: node, variant, key params (every one with ``full``), time,
    memory, outputs; then warnings and metrics."""
    data = review_data(run_dir)
    lines = [
        f"run {run_dir}  pipeline {data['pipeline'] or '?'}  started {data['started'] or '?'}  "
        f"status {data['status']}"
        + ("  (recording cut short: read up to the last finished node)" if data["truncated"] else "")
    ]
    if data["replayed_from"]:
        lines.append(f"replayed from {data['replayed_from']}")
    if not data["nodes"]:
        why = data["read_error"] if data["truncated"] else None
        lines.append(
            "no node recorded: the run stopped before its first node finished"
            + (f" ({why})" if why else "")
            + "; its pipeline is in pipeline.toml beside run.mcap"
        )
        return "\n".join(lines)
    header = ("node", "variant", "params", "status", "wall s", "peak MB", "outputs")
    rows = []
    for n in data["nodes"]:
        out_text = "; ".join(f"{p}: {s}" for p, s in n["outputs"].items()) or (n["error"] or "")
        params = ", ".join(f"{k}={v}" for k, v in flatten(n["params"]).items()) if full else _short_params(n["params"])
        rows.append(
            (
                n["node"],
                f"{n['kind']}/{n['plugin']}",
                params,
                n["status"],
                f"{n['wall_s']:.2f}",
                f"{n['peak_mb']:.0f}",
                out_text,
            )
        )
    if full:  # one node per block: every parameter does not fit a table column
        for r in rows:
            lines.append(f"{r[0]}  {r[1]}  {r[3]}  {r[4]} s  {r[5]} MB")
            lines.append(f"  params: {r[2] or '(none)'}")
            lines.append(f"  outputs: {r[6]}")
    else:
        widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header) - 1)]
        for r in [header, *rows]:
            lines.append("  ".join(str(c).ljust(w) for c, w in zip(r[:-1], widths)) + "  " + r[-1])
    for n in data["nodes"]:
        lines += [f"warning from {n['node']}: {w}" for w in n["warnings"]]
    for key, scalars in data["metrics"].items():
        lines.append(f"\nmetrics of {key}:")
        lines += [f"  {k:<36} {v:.4g}" for k, v in scalars.items()]
    return "\n".join(lines)


def metrics_of(rec: RunRecord) -> dict[str, dict[str, float]]:
    """Scalar metrics of every metrics output of a recording, keyed ``node.port``."""
    out = {}
    for name, port, _ in _metric_outputs(rec):
        art = rec.output(name, port)
        assert isinstance(art, Metrics)
        out[f"{name}.{port}"] = dict(art.scalars)
    return out


def _metric_outputs(rec: RunRecord) -> list[tuple[str, str, str]]:
    out = []
    for topic, meta in rec.channels.items():
        if meta.get("artifact") == "Metrics" and "/iterations/" not in topic:
            if rec.nodes.get(meta["node"], {}).get("status") in ("ok", "replayed"):
                out.append((meta["node"], meta["port"], topic))
    return out


def _verify_files(artifact: Artifact | None, context: str) -> None:
    """A sequence recorded by reference to its files must find them as they were, before anything runs."""
    if isinstance(artifact, MultiViewSequence) and artifact.files is not None:
        try:
            artifact.files.verify()
        except SourceFileError as exc:
            raise ReviewError(f"{context}, and {exc}") from None


def replay(
    run_dir: Path,
    start: str,
    out_dir: Path,
    registry: Registry,
    overrides: Sequence[str] = (),
    executor: Executor | None = None,
    compression: str = "lz4",
    log: Callable[[str], None] = print,
) -> tuple[RunResult, list[str]]:
    """Re-run ``start`` and everything downstream of it, loading every other node's outputs from the
    recording of ``run_dir``; ``overrides`` as for ``kinehull run --set``."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if run_dir.resolve() == out_dir.resolve():
        raise ReviewError("replay needs a new --out directory: it reads the original run while writing")
    rec = open_run(run_dir)
    toml_text = rec.run.get("pipeline_toml")
    if not toml_text:
        raise ReviewError(f"{run_dir / 'run.mcap'}: holds no pipeline record")
    raw = tomllib.loads(toml_text)
    if start not in raw.get("nodes", {}):
        raise PipelineError(f"replay --from {start!r}: no such node (nodes: {', '.join(raw.get('nodes', {}))})")
    raw = copy.deepcopy(raw)
    warnings = apply_overrides(raw, list(overrides), registry.parameter_names, registry.slot_defaults)
    pipeline = build_pipeline(raw, registry, f"{run_dir}/pipeline.toml")
    rerun_nodes = set(pipeline.downstream(start))
    # An override of an upstream node must take effect, not be silently replaced by the recording.
    for name in dict.fromkeys(item.partition("=")[0].split(".")[0] for item in overrides):
        if name not in rerun_nodes:
            extra = pipeline.downstream(name)
            warnings.append(
                f"--set on node {name!r} upstream of {start!r}: re-running it and its "
                f"dependents too ({', '.join(extra)})"
            )
            rerun_nodes.update(extra)
    preloaded: dict[str, dict[str, Artifact | None]] = {}
    for name in pipeline.order:
        if name in rerun_nodes:
            continue
        node = pipeline.nodes[name]
        info = rec.nodes.get(name, {})
        outputs: dict[str, Artifact | None] = {}
        for port in node.stage.outputs:
            if port in info.get("outputs", {}) and info["outputs"][port] is None:
                outputs[port] = None
                continue
            try:
                outputs[port] = rec.output(name, port)
            except KeyError as exc:
                raise ReviewError(f"cannot replay from {start!r}: upstream {exc.args[0]}") from None
            _verify_files(outputs[port], f"cannot replay from {start!r}: {name}.{port} was recorded by reference")
        preloaded[name] = outputs
    result = run_pipeline(
        pipeline,
        out_dir,
        registry,
        executor,
        preloaded=preloaded,
        log=log,
        replayed_from=str(run_dir),
        compression=compression,
    )
    return result, warnings
