"""Whole rigid temporal-SFS pipeline: wall time per stage and its share, at one or more image sizes.

    .venv/bin/python benchmarks/bench_rigid_pipeline.py --frames 8 --sizes 320x240 640x480

The accuracy figures of the pipeline come from the evaluator node, printed at the end of each run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from kinehull.pipeline import load_pipeline
from kinehull.registry import load_registry
from kinehull.runner import run_pipeline

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "rigid_sfs.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--sizes", nargs="+", default=["320x240", "640x480"])
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="extra pipeline overrides")
    args = ap.parse_args()
    registry = load_registry()
    for size in args.sizes:
        w, h = size.split("x")
        overrides = [f"source.frames={args.frames}", f"source.width={w}", f"source.height={h}", *args.overrides]
        pipeline, _ = load_pipeline(PIPELINE, registry, overrides)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = run_pipeline(pipeline, Path(tmp) / "run", registry, log=lambda s: None)
            total = time.perf_counter() - t0
        print(f"\n{size}, {args.frames} frames: {total:.1f} s in all")
        for name, node in result.nodes.items():
            print(f"  {name:<16} {node.wall_s:8.2f} s  {node.wall_s / total:6.1%}   recorder {node.record_s:6.2f} s")
        metrics = result.output("evaluate", "metrics")
        for key, value in metrics.scalars.items():  # type: ignore[union-attr]
            print(f"  {key:<32} {value:.4g}")


if __name__ == "__main__":
    main()
