"""Parameter and variant sweeps: every combination of a grid as its own complete run directory,
one table of results, a plot per metric, resumable, with shared upstream work replayed.

A study folder holds ``study.json`` (the grid, the settings and one row per run), ``study.csv``
(the same rows), ``runs/<name>/`` (complete run directories) and ``plots/*.png``.
"""

from __future__ import annotations

import csv
import itertools
import json
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kinehull.executor import Executor, SequentialExecutor
from kinehull.metrics_files import strict_json
from kinehull.pipeline import Pipeline, PipelineError, load_pipeline, parse_value, toml_value
from kinehull.registry import Registry, load_registry
from kinehull.review import ReviewError, open_run, replay, review_data
from kinehull.runner import run_pipeline

STUDY_FORMAT = 1
DATA_AXIS = "data"  # the column of a study over several captures (--data A --data B)


@dataclass(frozen=True)
class Axis:
    """One swept setting: ``key`` as ``--set`` names it (``align.plugin``, ``source.noise.x``) and its
    values as typed (``parse_value``), in the order given."""

    key: str
    values: tuple[Any, ...]


def parse_grid(items: Sequence[str]) -> list[Axis]:
    """``["align.plugin=a,b", "source.frames=4,8"]`` -> axes; raises PipelineError on a bad item."""
    axes: list[Axis] = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or "." not in key or not text.strip():
            raise PipelineError(f"--grid {item!r}: expected node.param=value1,value2,...")
        if key in (a.key for a in axes):
            raise PipelineError(f"--grid {item!r}: {key} is swept twice")
        values = tuple(parse_value(v.strip()) for v in text.split(","))
        if len(set(map(repr, values))) != len(values):
            raise PipelineError(f"--grid {item!r}: a value is repeated")
        axes.append(Axis(key, values))
    if not axes:
        raise PipelineError("a sweep needs at least one --grid")
    return axes


def _slug(value: Any) -> str:
    text = Path(value).name if isinstance(value, Path) else str(value)
    return re.sub(r"[^A-Za-z0-9._+-]+", "-", text).strip("-")[:40] or "x"


@dataclass(frozen=True)
class Combination:
    """One run of the study: its folder name and its setting per axis."""

    name: str
    setting: dict[str, Any]

    def overrides(self) -> list[str]:
        return [f"{k}={toml_value(v)}" for k, v in self.setting.items() if k != DATA_AXIS]


def combinations(axes: Sequence[Axis]) -> list[Combination]:
    """Every combination, the last axis varying fastest; names are stable for a given grid."""
    out = []
    for k, values in enumerate(itertools.product(*(a.values for a in axes))):
        setting = dict(zip((a.key for a in axes), values))
        name = f"{k:03d}_" + "_".join(_slug(v) for v in values)
        out.append(Combination(name, setting))
    return out


def metric_columns(metrics: dict[str, dict[str, float]]) -> dict[str, float]:
    """``{"evaluate.metrics": {"x": 1}}`` -> ``{"evaluate.x": 1}`` (other ports keep their name)."""
    out = {}
    for node_port, scalars in metrics.items():
        node, _, port = node_port.partition(".")
        prefix = node if port == "metrics" else node_port
        out.update({f"{prefix}.{name}": value for name, value in scalars.items()})
    return out


def _eta(elapsed: float, finished: int, left: int) -> str:
    return (
        ""
        if finished == 0
        else f", {finished / elapsed * 60:.1f} runs/min, about {elapsed / finished * left:.0f} s left"
    )


@dataclass(frozen=True)
class Reuse:
    """How a combination reuses a finished run: replay ``run`` from node ``start`` with ``changes``."""

    run: Combination
    start: str
    changes: tuple[str, ...]


@dataclass(frozen=True)
class RunTask:
    """One combination's work as plain values, so that it can run in another process: a full run
    of the pipeline with its overrides, or a replay of ``replay_from`` from ``start`` with ``changes``."""

    name: str
    pipeline: str
    overrides: tuple[str, ...]
    data: str | None
    target: str
    replay_from: str | None = None
    start: str | None = None
    changes: tuple[str, ...] = ()


def execute(task: RunTask, registry: Registry | None = None, executor: Executor | None = None) -> str:
    """Do one run (in this process, or in a worker: then with its own registry); returns its name."""
    registry = registry or load_registry(warn=lambda s: None)
    quiet = lambda s: None  # noqa: E731 - the study prints one line per run
    if task.replay_from is None or task.start is None:
        data = None if task.data is None else Path(task.data)
        pipeline, _ = load_pipeline(Path(task.pipeline), registry, list(task.overrides), data)
        run_pipeline(pipeline, Path(task.target), registry, executor, log=quiet)
    else:
        replay(Path(task.replay_from), task.start, Path(task.target), registry, list(task.changes), executor, log=quiet)
    return task.name


@dataclass
class Study:
    """A sweep in a study folder. ``run`` does the combinations not yet complete."""

    pipeline: Path
    axes: list[Axis]
    out: Path
    registry: Registry
    overrides: Sequence[str] = ()
    data: Sequence[Path] = ()
    log: Callable[[str], None] = print

    def __post_init__(self) -> None:
        if self.data:
            self.axes = [*self.axes, Axis(DATA_AXIS, tuple(str(Path(d)) for d in self.data))]
        self.combos = combinations(self.axes)
        self._rows: dict[str, dict[str, Any]] = {}
        self.runs_dir = self.out / "runs"
        self._check_same_study()

    # --- the study's identity ------------------------------------------------------------------------
    def _describe(self) -> dict[str, Any]:
        return {
            "format": STUDY_FORMAT,
            "pipeline": str(self.pipeline),
            "grid": {a.key: list(a.values) for a in self.axes},
            "overrides": list(self.overrides),
        }

    def _check_same_study(self) -> None:
        path = self.out / "study.json"
        if not path.exists():
            return
        try:
            before = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ReviewError(f"{path}: not a readable study ({exc}); use another --out") from None
        mine = self._describe()
        if {k: before.get(k) for k in mine} != mine:
            raise ReviewError(
                f"{self.out} holds another study (its grid, pipeline or --set differ: {path}); "
                "resume it with the same arguments, or use another --out"
            )

    # --- running -------------------------------------------------------------------------------------
    def _is_complete(self, combo: Combination) -> bool:
        try:
            return open_run(self.runs_dir / combo.name).status == "ok"
        except ReviewError:
            return False

    def _load(self, combo: Combination) -> Pipeline:
        data = combo.setting.get(DATA_AXIS)
        pipeline, warnings = load_pipeline(
            self.pipeline, self.registry, [*self.overrides, *combo.overrides()], None if data is None else Path(data)
        )
        for w in warnings:
            self.log(f"  warning: {w}")
        return pipeline

    def _reuse(self, combo: Combination, pipeline: Pipeline, done: list[Combination]) -> Reuse | None:
        """The finished run whose recording leaves the most nodes to reuse; None when every node
        must run (no such run, or the source differs, or a wire is swept)."""
        if any(".inputs." in key for key in combo.setting):
            return None
        best: tuple[int, Reuse] | None = None
        for other in done:
            keys = [k for k in combo.setting if repr(combo.setting[k]) != repr(other.setting[k])]
            if DATA_AXIS in keys:
                continue
            nodes = {k.split(".")[0] for k in keys}
            if not nodes <= set(pipeline.order):  # ``pipeline.seed``: every node sees it
                continue
            rerun = set().union(*(pipeline.downstream(n) for n in nodes)) if nodes else set()
            if len(rerun) == len(pipeline.order):
                continue
            if best is None or len(rerun) < best[0]:
                start = next(n for n in pipeline.order if n in nodes)
                changes = tuple(f"{k}={toml_value(combo.setting[k])}" for k in keys)
                best = (len(rerun), Reuse(other, start, changes))
        return None if best is None else best[1]

    def _task(self, combo: Combination, reuse: Reuse | None) -> RunTask:
        data = combo.setting.get(DATA_AXIS)
        target = str(self.runs_dir / combo.name)
        overrides = (*self.overrides, *combo.overrides())
        if reuse is None:
            return RunTask(combo.name, str(self.pipeline), overrides, data, target)
        self.log(
            f"  {combo.name}: re-running from {reuse.start!r}; the nodes before it are replayed from {reuse.run.name}"
        )
        replay_from = str(self.runs_dir / reuse.run.name)
        return RunTask(combo.name, str(self.pipeline), overrides, data, target, replay_from, reuse.start, reuse.changes)

    def _wave(self, todo: list[Combination], done: list[Combination]) -> list[RunTask]:
        """The runs that can start now: every one that needs no other, and every one that replays
        a complete run; one that could replay a run of this wave waits for the next."""
        wave: list[Combination] = []
        tasks = []
        for combo in todo:
            reuse = self._reuse(combo, self._load(combo), [*done, *wave])
            if reuse is None or reuse.run in done:
                wave.append(combo)
                tasks.append(self._task(combo, reuse))
        return tasks

    def run(self, executor: Executor | None = None) -> list[dict[str, Any]]:
        """Do every combination not yet complete. With the sequential executor the runs go one at
        a time (each using the executor for its frames); with a process pool or Dask the runs are
        the tasks, in waves: those that need no other run, then those that replay one of them."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(exist_ok=True)
        done = [c for c in self.combos if self._is_complete(c)]
        if done:
            self.log(f"study {self.out}: {len(done)} of {len(self.combos)} runs already complete, skipped")
        todo = [c for c in self.combos if c not in done]
        t0, n0 = time.perf_counter(), len(done)
        rows = self._write(done)
        parallel = executor is not None and not isinstance(executor, SequentialExecutor)
        while todo:
            eta = _eta(time.perf_counter() - t0, len(done) - n0, len(todo))
            if parallel:
                assert executor is not None
                tasks = self._wave(todo, done)
                self.log(
                    f"[{len(done) + 1}-{len(done) + len(tasks)}/{len(self.combos)}] {len(tasks)} runs at once{eta}"
                )
                executor.map(execute, tasks)
                names = {t.name for t in tasks}
                finished = [c for c in todo if c.name in names]
            else:
                self.log(f"[{len(done) + 1}/{len(self.combos)}] {todo[0].name}{eta}")
                combo = todo[0]
                execute(self._task(combo, self._reuse(combo, self._load(combo), done)), self.registry, executor)
                finished = todo[:1]
            done += finished
            todo = [c for c in todo if c not in finished]
            rows = self._write(done)
        self.log(f"study {self.out}: {len(rows)} runs in study.csv; {len(self.plot(rows))} plots in plots/")
        return rows

    # --- results -------------------------------------------------------------------------------------
    def _row(self, combo: Combination) -> dict[str, Any]:
        """A finished run's row, read from its recording once (the table is rewritten after every run)."""
        if combo.name in self._rows:
            return self._rows[combo.name]
        data = review_data(self.runs_dir / combo.name)
        wall = sum(n["wall_s"] for n in data["nodes"])
        row = {"run": combo.name, **combo.setting, "status": data["status"], "wall_s": wall,
               **metric_columns(data["metrics"])}  # fmt: skip
        self._rows[combo.name] = row
        return row

    def _write(self, done: Sequence[Combination]) -> list[dict[str, Any]]:
        rows = [self._row(c) for c in self.combos if c in done]
        columns = list(dict.fromkeys(k for r in rows for k in r)) or ["run", *(a.key for a in self.axes)]
        with open(self.out / "study.csv", "w", newline="") as f:
            w = csv.DictWriter(f, columns, restval="")
            w.writeheader()
            w.writerows(rows)
        doc = {**self._describe(), "runs": strict_json(rows), "complete": len(rows) == len(self.combos)}
        tmp = self.out / "study.json.tmp"
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=False))
        tmp.replace(self.out / "study.json")
        return rows

    def plot(self, rows: list[dict[str, Any]]) -> list[Path]:
        """One PNG per metric and swept axis: the metric against the axis's values, a line per
        setting of the other axes. Returns the files written."""
        from kinehull.study_plots import plot_metric

        keys = {a.key for a in self.axes} | {"run", "status", "wall_s"}
        metrics = [k for k in dict.fromkeys(k for r in rows for k in r) if k not in keys]
        folder = self.out / "plots"
        folder.mkdir(exist_ok=True)
        written = []
        for metric in [*metrics, "wall_s"]:
            for axis in self.axes:
                others = [a.key for a in self.axes if a.key != axis.key]
                path = folder / f"{_slug(metric)}__vs__{_slug(axis.key)}.png"
                if plot_metric(rows, metric, axis.key, list(axis.values), others, path):
                    written.append(path)
        return written
