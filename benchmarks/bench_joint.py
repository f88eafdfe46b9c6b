"""One joint from a studio exercise with ``pipelines/joint.toml``: where the time goes per stage, and
the accuracy (joint centre mm, hinge axis deg, segmentation right / neither / recall %, EM iterations).

The anchor is the same pipeline with every EM iteration aligning its parts afresh (chained from the
reference, ``em.cold_iterations`` = ``em.max_iterations``); the default re-aligns from the last
motion after two fresh iterations.

    .venv/bin/python benchmarks/bench_joint.py                 # 40-frame left_elbow, 320x240
    .venv/bin/python benchmarks/bench_joint.py --quick         # 20 frames, 500 CSPs per alignment, 3 iterations
    .venv/bin/python benchmarks/bench_joint.py --set source.motion=exercise:left_shoulder --set ...
    .venv/bin/python benchmarks/bench_joint.py --measure --set ...  # one run's figures, no anchor
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from kinehull.pipeline import load_pipeline
from kinehull.registry import load_registry
from kinehull.runner import RunResult, run_pipeline

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "joint.toml"
FULL = ["source.frames=40"]  # the shipped pipeline has 20; the brief asks for a 40-frame exercise
#: The test's setting (tests/test_em.py): the EM needs 320x240 and about 20 frames for the forearm.
QUICK = ["source.frames=20", "init.max_points=500", "em.aligner.max_points=500", "em.max_iterations=3"]
STAGES = ("source", "csp", "init", "em", "joint", "evaluate")
METRICS = (
    "joint_centre_error_mm",
    "joint_line_error_mm",
    "joint_axis_error_deg",
    "segmentation_right_pct",
    "neither_pct",
    "moving_part_recall_pct",
    "joint_residual_mm",
)


def run(overrides: list[str]) -> RunResult:
    registry = load_registry()
    pipeline, _ = load_pipeline(PIPELINE, registry, overrides)
    return run_pipeline(pipeline, Path(tempfile.mkdtemp()) / "run", registry, log=lambda s: None)


def figures(result: RunResult) -> dict:
    m = result.output("evaluate", "metrics").scalars  # type: ignore[union-attr]
    conv = result.output("em", "convergence").scalars  # type: ignore[union-attr]
    out = {k: round(float(m[k]), 2) for k in METRICS if k in m}
    out["iterations"] = int(conv["iterations"])
    out["converged"] = bool(conv["converged"])
    out["within_tolerance"] = bool(conv.get("within_tolerance", 0.0))
    return out


def rows(quick: bool, overrides: list[str] | None = None) -> list[dict]:
    base = [*(QUICK if quick else FULL), *(overrides or [])]
    default = run(base)
    cold = run([*base, "em.cold_iterations=100"])
    size = " ".join(base)
    out = []
    for stage in STAGES:
        t, a = default.nodes[stage].wall_s, cold.nodes[stage].wall_s
        out.append(
            {"stage": stage, "size": size, "time_s": t, "anchor": "EM all fresh", "anchor_time_s": a, "ratio": a / t}
        )
    out[STAGES.index("em")].update(figures(default))
    out[STAGES.index("em")].update({f"anchor_{k}": v for k, v in figures(cold).items()})
    return out


def measure(overrides: list[str]) -> dict:
    """One run's accuracy figures and per-stage wall times (s), without the anchor."""
    result = run(overrides)
    times = {f"{s}_s": round(result.nodes[s].wall_s, 1) for s in STAGES}
    return {**figures(result), **times, "run": str(result.out_dir)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="pipeline override, repeatable")
    ap.add_argument("--measure", action="store_true", help="one run's figures only (no anchor run)")
    args = ap.parse_args()
    if args.measure:
        print(" ".join(args.overrides), measure([*(QUICK if args.quick else FULL), *args.overrides]), flush=True)
        return
    for r in rows(args.quick, args.overrides):
        extra = {k: v for k, v in r.items() if k not in ("stage", "size", "time_s", "anchor", "anchor_time_s", "ratio")}
        print(
            f"{r['stage']:9s} {r['time_s']:8.2f} s   {r['anchor']}: {r['anchor_time_s']:8.2f} s   "
            f"ratio {r['ratio']:.2f}   {extra if extra else ''}"
        )
    print(f"size: {r['size']}")


if __name__ == "__main__":
    main()
