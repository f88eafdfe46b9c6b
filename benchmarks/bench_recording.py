"""Recording overhead on the visual-hull pipeline: wall time of a recorded run against the same
run with the recorders replaced by a no-op (the baseline, measured in the same process), as a share
of the recorded run's wall time. ``overhead`` is the median over interleaved (recorded, baseline)
pairs, which a drifting machine moves least; ``best-of`` compares the fastest of each. Also prints
the best times, the recorder thread's own busy time, and a second baseline without the run's
thread caps (kinehull.threads), to show the caps cost nothing.

    .venv/bin/python benchmarks/bench_recording.py [--frames 1 4] [--sizes 320x240 640x480]
    .venv/bin/python benchmarks/bench_recording.py --pipeline pipelines/rigid_sfs.toml --repeats 2 --compression lz4
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
import time
from pathlib import Path

from kinehull import runner
from kinehull.pipeline import load_pipeline
from kinehull.registry import load_registry
from kinehull.runner import run_pipeline

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "visual_hull.toml"


class NullRecorder:
    """Stands in for RunRecorder: records nothing."""

    warnings: list[str] = []
    rrd_pid = None

    def __init__(self, out_dir: Path, run_meta: dict, compression: str = "lz4") -> None:
        pass

    def outputs(self, *args: object, **kwargs: object) -> None:
        pass

    node = outputs

    def close(self, status: str) -> dict:
        return {}


def timed_run(  # type: ignore[no-untyped-def]
    pipeline, registry, record: bool, compression: str = "lz4", caps: bool = True
) -> tuple[float, float]:
    """(wall s, recorder busy s) of one run; ``caps=False`` runs without the thread caps."""
    real, limits = runner.RunRecorder, runner.run_limits
    runner.RunRecorder = real if record else NullRecorder  # type: ignore[misc]
    runner.run_limits = limits if caps else contextlib.nullcontext  # type: ignore[assignment]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = run_pipeline(pipeline, Path(tmp) / "run", registry, log=lambda s: None, compression=compression)
            return time.perf_counter() - t0, sum(n.record_s for n in result.nodes.values())
    finally:
        runner.RunRecorder, runner.run_limits = real, limits  # type: ignore[misc]


def measure(path: Path, overrides: list[str], repeats: int, compression: str) -> tuple[float, ...]:
    """Best-of-``repeats`` (recorded, baseline, uncapped baseline wall s, recorder busy s), then the
    median over the interleaved repeats of each pair's overhead (robust to the machine drifting)."""
    registry = load_registry()
    pipeline, _ = load_pipeline(path, registry, overrides)
    timed_run(pipeline, registry, True)  # warm caches (imports, ray grids) before timing either
    recorded, baseline, uncapped, busy = [], [], [], []
    for _ in range(repeats):
        wall, rec = timed_run(pipeline, registry, True, compression)
        recorded.append(wall)
        busy.append(rec)
        baseline.append(timed_run(pipeline, registry, False)[0])
        uncapped.append(timed_run(pipeline, registry, False, caps=False)[0])
    paired = statistics.median((r - b) / r for r, b in zip(recorded, baseline))
    return min(recorded), min(baseline), min(uncapped), min(busy), paired


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--sizes", nargs="+", default=["320x240", "640x480"])
    ap.add_argument("--resolution", type=int, default=96)
    ap.add_argument("--repeats", type=int, default=25)
    ap.add_argument("--compression", nargs="+", default=["lz4", "zstd"])
    ap.add_argument("--pipeline", type=Path, help="time this pipeline file as it is (no frame/size overrides)")
    args = ap.parse_args()
    header = ("mcap", "frames", "size", "recorded s", "baseline s", "uncapped s", "writer busy s")
    header += ("overhead", "best-of")
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, (5, 6, 8, 10, 10, 10, 13, 9, 8))))
    for compression in args.compression:
        cases: list[tuple[str, str, list[str]]] = [("-", "-", [])] if args.pipeline else []
        for size in [] if args.pipeline else args.sizes:
            w, h = size.split("x")
            for frames in args.frames:
                overrides = [f"source.frames={frames}", f"source.width={w}", f"source.height={h}"]
                cases.append((str(frames), size, [*overrides, f"hull.resolution={args.resolution}"]))
        for frames_text, size, overrides in cases:
            rec, base, free, busy, paired = measure(args.pipeline or PIPELINE, overrides, args.repeats, compression)
            times = f"{rec:10.3f} {base:10.3f} {free:10.3f} {busy:13.3f}"
            print(f"{compression:>5} {frames_text:>6} {size:>8} {times} {paired:9.1%} {(rec - base) / rec:8.1%}")


if __name__ == "__main__":
    main()
