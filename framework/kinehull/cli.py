"""The ``kinehull`` command line."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import traceback
from pathlib import Path

from kinehull import __version__
from kinehull.artifacts import Metrics
from kinehull.errors import InputError
from kinehull.executor import EXECUTORS, make_executor
from kinehull.metrics_files import strict_json
from kinehull.pipeline import PIPELINES, Pipeline, PipelineError, load_pipeline, pipeline_path
from kinehull.recording import rrd_lock
from kinehull.recording.mcap_store import NotARecordingError
from kinehull.recording.rrd_convert import mcap_to_rrd
from kinehull.recording.writer import RecordingError
from kinehull.registry import Registry, RegistryError, load_registry
from kinehull.review import ReviewError, replay, review_data, review_text
from kinehull.rundir import RunDirError, check_rrd_target
from kinehull.runner import RunError, explains_itself, run_pipeline
from kinehull.stage import type_name
from kinehull.viewer import has_display, view_command, viewer_env

DEMO_PIPELINE = "rigid_sfs.toml"
#: The demo's second job, the body model of the studio acquisition, at small settings to stay short.
DEMO_BODY_MODEL = "body_model.toml"
DEMO_BODY_MODEL_SETTINGS = (
    "source.frames=8",
    "source.width=160",
    "source.height=120",
    "model.segmentation.plugin=studio-truth",
    # the true motions: refining them against 160x120 images would only add the image error's bias
    "model.joints.plugin=robust-svd",
    # every CSP: at 160x120 a pixel spans enough texture that the filter drops the CSPs near the
    # hinges and those the tracker reads (docs/csp.md)
    "model.csp.max_colour_rms=0",
)
#: The demo's third job: that model tracked through a new studio clip (no data from outside the checkout),
#: lit as body_model.toml lights the acquisition: the model's colours are what that light made (a
#: Lambert-lit clip biased the legs' twist 8-15 deg from frame 0; docs/tracking.md).
DEMO_MOCAP = "mocap.toml"
DEMO_MOCAP_SETTINGS = (
    "source.motion=exercise:left_shoulder",
    "source.frames=40",
    "source.start=0",
    "source.width=160",
    "source.height=120",
    "source.light=none",
)


def cmd_plugins(args: argparse.Namespace, registry: Registry) -> int:
    for kind, info in registry.kinds().items():
        stages = [s for s in registry.stages() if s.kind == kind]
        print(f"\n{kind}: {info.description}")
        if not stages:
            print("  (no variant installed)")
        for s in stages:
            print(f"  {s.key()}  {s.describe()}")
            for label, ports in (("in ", s.inputs), ("out", s.outputs)):
                for port, p in ports.items():
                    opt = " (optional)" if p.optional else ""
                    print(f"      {label} {port}: {p.type.type_name}{opt}  {p.doc}")
            for fname, f in s.Params.model_fields.items():
                default = "required" if f.is_required() else repr(f.get_default(call_default_factory=True))
                print(f"      param {fname}: {type_name(f.annotation)} = {default}  {f.description or ''}")
    if registry.broken:
        print("\nplugins that failed to load (left out):")
        for b in registry.broken:
            print(f"  {b}")
    return 0


def _run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a parameter, a node's variant (NODE.plugin=NAME) or a wire (NODE.inputs.PORT=SRC.PORT)",
    )
    p.add_argument(
        "--executor",
        choices=list(EXECUTORS),
        default="sequential",
        help="how per-frame work (and a sweep's runs) are mapped (default: sequential)",
    )
    p.add_argument("--workers", type=int, default=0, help="process pool or local Dask cluster size (0: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="--executor dask: a running scheduler (tcp://host:8786)")
    p.add_argument(
        "--compression",
        choices=["lz4", "zstd", "none"],
        default="lz4",
        help="run.mcap chunk compression: lz4 is faster, zstd about 1.9x smaller (default: lz4)",
    )


def cmd_run(args: argparse.Namespace, registry: Registry) -> int:
    pipeline, warnings = load_pipeline(pipeline_path(args.pipeline), registry, args.overrides, args.data)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    return _execute(pipeline, Path(args.out), registry, args)


def _execute(pipeline: Pipeline, out: Path, registry: Registry, args: argparse.Namespace) -> int:
    executor = make_executor(args.executor, args.workers, args.scheduler)
    try:
        run_pipeline(pipeline, out, registry, executor, compression=args.compression)
    finally:
        executor.close()
    print(f"\nrun written to {out} (review: kinehull review {out}; view: kinehull view {out})")
    return 0


def cmd_review(args: argparse.Namespace, registry: Registry) -> int:
    if args.json:
        print(json.dumps(strict_json(review_data(Path(args.run))), indent=2, allow_nan=False))
    else:
        print(review_text(Path(args.run), full=args.full))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from kinehull.compare import compare_runs, comparison_csv, comparison_rrd, comparison_text

    c = compare_runs([Path(r) for r in args.runs])
    print(comparison_csv(c) if args.csv else comparison_text(c), end="" if args.csv else "\n")
    if args.rrd:
        for problem in comparison_rrd(c, Path(args.rrd)):
            print(f"warning: not drawn: {problem}", file=sys.stderr)
        print(f"side-by-side recording: {args.rrd} (kinehull view {args.rrd})", file=sys.stderr)
    return 0


def cmd_sweep(args: argparse.Namespace, registry: Registry) -> int:
    from kinehull.sweep import Study, parse_grid

    study = Study(
        pipeline_path(args.pipeline), parse_grid(args.grid), Path(args.out), registry, args.overrides, args.data
    )
    executor = make_executor(args.executor, args.workers, args.scheduler)
    try:
        study.run(executor)
    finally:
        executor.close()
    print(f"\nstudy written to {args.out} (study.csv, study.json, plots/, runs/)")
    return 0


def cmd_replay(args: argparse.Namespace, registry: Registry) -> int:
    executor = make_executor(args.executor, args.workers, args.scheduler)
    try:
        _, warnings = replay(
            Path(args.run), args.start, Path(args.out), registry, args.overrides, executor, args.compression
        )
    finally:
        executor.close()
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"\nreplay written to {args.out}")
    return 0


def cmd_rrd(args: argparse.Namespace, registry: Registry) -> int:
    run = Path(args.run)
    mcap = run / "run.mcap"
    if not mcap.is_file():
        raise ReviewError(f"{mcap}: no kinehull recording here")
    out = Path(args.out) if args.out else run / "run.rrd"
    check_rrd_target(run, out)
    if rrd_lock.being_written(out):
        raise RunDirError(f"{out}: the rerun writer is still finishing it; wait (kinehull view {run} waits for it)")
    # Written aside and moved into place, so a failure never leaves half a file where a good one was.
    partial = out.with_name(f".{out.name}.partial")
    try:
        problems = mcap_to_rrd(mcap, partial)
        partial.replace(out)
    finally:
        partial.unlink(missing_ok=True)
    for text in problems:
        print(f"warning: not drawn: {text}", file=sys.stderr)
    print(f"{out} rebuilt from {mcap}")
    return 0


def cmd_view(args: argparse.Namespace, registry: Registry) -> int:
    rrd = Path(args.run) if args.run.endswith(".rrd") else Path(args.run) / "run.rrd"
    if not rrd.is_file():
        raise ReviewError(f"{rrd}: no rerun recording here")
    rrd_lock.wait_until_written(rrd, lambda: print(f"waiting for the rerun writer to finish {rrd} ..."))
    web = args.web or not has_display()
    cmd = view_command(rrd, web, args.port)
    if args.print_only:
        print(" ".join(cmd))
        return 0
    if web:
        print(
            f"no display found: serving the web viewer on http://127.0.0.1:{args.port} (Ctrl-C to stop)\n"
            f"or open {rrd} with a rerun viewer elsewhere: rerun {rrd}"
        )
    try:
        code = subprocess.call(cmd, env=viewer_env())
    except KeyboardInterrupt:
        return 0
    except OSError as exc:
        raise ReviewError(f"could not start the rerun viewer ({' '.join(cmd[:3])}): {exc}") from None
    if code != 0:
        print(f"kinehull: the rerun viewer exited with status {code}", file=sys.stderr)
    return code


def cmd_demo(args: argparse.Namespace, registry: Registry) -> int:
    path = PIPELINES / DEMO_PIPELINE
    if not path.is_file():
        raise PipelineError(f"{path}: the demo pipeline is missing (kinehull must run from a source checkout)")
    pipeline, _ = load_pipeline(path, registry, args.overrides)
    _execute(pipeline, Path(args.out), registry, args)
    print()
    print(review_text(Path(args.out)))
    model = Path(f"{args.out}-body-model")
    print(
        f"\nbody model -> {model}\n(at demo settings the studio's true segmentation stands in for the EM loop, "
        "which needs 20 frames at 320x240 per exercise, about 4 minutes: kinehull run body_model)"
    )
    _demo_step(DEMO_BODY_MODEL, DEMO_BODY_MODEL_SETTINGS, model, registry, args)
    clip = Path(f"{args.out}-mocap")
    print(f"\nthat model tracked through a new clip -> {clip}")
    model_file = f"model.path={model / 'artifacts' / 'model.json'}"
    _demo_step(DEMO_MOCAP, (*DEMO_MOCAP_SETTINGS, model_file), clip, registry, args)
    return 0


def _demo_step(name: str, settings: tuple[str, ...], out: Path, registry: Registry, args: argparse.Namespace) -> None:
    """Run a shipped pipeline at the demo's settings and print its evaluation table."""
    print(f"({name}: {', '.join(settings)})")
    pipeline, _ = load_pipeline(PIPELINES / name, registry, settings)
    executor = make_executor(args.executor, args.workers, args.scheduler)
    try:
        result = run_pipeline(pipeline, out, registry, executor, compression=args.compression)
    finally:
        executor.close()
    metrics = result.output("evaluate", "metrics")
    if isinstance(metrics, Metrics):
        print("\n" + str(metrics.meta.get("table", metrics.summary())))


def build_parser(registry: Registry) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kinehull", description="Shape, kinematics and motion from multi-camera silhouettes."
    )
    parser.add_argument("--version", action="version", version=f"kinehull {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of every error")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plugins", help="list every registered stage variant with its ports and parameters")
    p.set_defaults(func=cmd_plugins)

    p = sub.add_parser("run", help="run a pipeline file")
    p.add_argument("pipeline", help="pipeline file, or the name of a shipped one (visual_hull)")
    p.add_argument("--out", required=True, help="run directory to write")
    p.add_argument(
        "--data",
        type=Path,
        help="run on data on disk in place of the built-in source: an EasyMocap-layout capture, or an "
        "acquisition folder for a pipeline whose source yields one (body_model)",
    )
    _run_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("review", help="what each stage of a run did")
    p.add_argument("run")
    p.add_argument("--full", action="store_true", help="every parameter of every node (as --set names them)")
    p.add_argument("--json", action="store_true", help="the review as JSON (nodes, parameters, metrics)")
    p.set_defaults(func=cmd_review)

    p = sub.add_parser("sweep", help="every combination of a parameter/variant grid as a run, with a table and plots")
    p.add_argument("pipeline", help="pipeline file, or the name of a shipped one")
    p.add_argument(
        "--grid",
        action="append",
        required=True,
        metavar="NODE.PARAM=V1,V2,...",
        help="a swept setting (repeat for a grid); NODE.plugin=A,B sweeps variants",
    )
    p.add_argument("--data", type=Path, action="append", default=[], help="a capture (repeat: one more axis)")
    p.add_argument("--out", required=True, help="study folder (re-running it skips the complete runs)")
    _run_args(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("compare", help="runs side by side: pipeline differences, time, memory, metrics")
    p.add_argument("runs", nargs="+", metavar="RUN", help="two or more run directories")
    p.add_argument("--csv", action="store_true", help="the comparison as CSV")
    p.add_argument("--rrd", metavar="FILE", help="also write one rerun recording with the runs side by side")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("replay", help="re-run a recorded run from one node on, with overrides")
    p.add_argument("run")
    p.add_argument("--from", dest="start", required=True, help="first node to re-run")
    p.add_argument("--out", required=True)
    _run_args(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("view", help="open a run in the rerun viewer (web viewer on loopback without a display)")
    p.add_argument("run")
    p.add_argument("--web", action="store_true", help="serve the web viewer even if a display exists")
    p.add_argument("--port", type=int, default=9090)
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("rrd", help="rebuild a run's rerun recording from its run.mcap")
    p.add_argument("run")
    p.add_argument("--out", help="where to write it (default: RUN/run.rrd)")
    p.set_defaults(func=cmd_rrd)

    p = sub.add_parser("demo", help="the main job on the built-in synthetic capture, start to finish")
    p.add_argument("--out", default="runs/demo")
    _run_args(p)
    p.set_defaults(func=cmd_demo)

    registry.add_commands(sub)
    return parser


#: Errors that explain a bad input (file, parameter, folder): one line, never a traceback.
INPUT_ERRORS = (PipelineError, RegistryError, ReviewError, InputError, RunDirError, NotARecordingError)


def _notes(exc: BaseException) -> str:
    return "".join(f"\n  {note}" for note in getattr(exc, "__notes__", ()))


def _report(exc: BaseException) -> int:
    """Print what went wrong, as the user needs it; returns the exit status."""
    if isinstance(exc, INPUT_ERRORS):
        print(f"kinehull: error: {exc}{_notes(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, RunError | RecordingError):
        print(f"kinehull: error: {exc}{_notes(exc)}", file=sys.stderr)
        cause = exc.__cause__
        if isinstance(exc, RunError) and cause is not None and not explains_itself(cause):
            print("the stage's traceback (an unexpected error: please report it):", file=sys.stderr)
            traceback.print_exception(cause, file=sys.stderr)
        return 1
    if isinstance(exc, KeyboardInterrupt):
        print(f"kinehull: interrupted; what finished is recorded{_notes(exc)}", file=sys.stderr)
        return 130
    print(
        f"kinehull: internal error: {type(exc).__name__}: {exc} (a bug: please report it with this traceback)",
        file=sys.stderr,
    )
    traceback.print_exception(exc, file=sys.stderr)
    return 3


def main(argv: list[str] | None = None) -> int:
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        registry = load_registry()
        args = build_parser(registry).parse_args(argv)
        if getattr(args, "func", None) is None:
            return 2
        if args.func in (cmd_plugins, cmd_run, cmd_review, cmd_replay, cmd_rrd, cmd_view, cmd_demo, cmd_sweep):
            code = int(args.func(args, registry))
        else:
            code = int(args.func(args))
        sys.stdout.flush()  # a reader that went away shows here, in the handler below, not at exit
        return code
    except BrokenPipeError:  # output piped into `head` and the like, which stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    except (Exception, KeyboardInterrupt) as exc:
        if debug:
            raise
        return _report(exc)


if __name__ == "__main__":
    sys.exit(main())
