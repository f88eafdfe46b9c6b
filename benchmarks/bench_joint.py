"""One joint from a studio exercise with ``pipelines/joint.toml``: where the time goes per stage, and
the accuracy (joint centre mm, hinge axis deg, segmentation right / neither / recall %, EM iterations).

The anchor is the same pipeline with every EM iteration aligning its parts afresh (chained from the
reference, ``em.cold_iterations`` = ``em.max_iterations``); the default re-aligns from the last
motion after two fresh iterations.

    .venv/bin/python benchmarks/bench_joint.py                 # 40-frame left_elbow, 320x240
    .venv/bin/python benchmarks/bench_joint.py --quick         # 20 frames, 500 CSPs per alignment, 3 iterations
    .venv/bin/python benchmarks/bench_joint.py --set source.motion=exercise:left_shoulder --set ...
    .venv/bin/python benchmarks/bench_joint.py --measure --set ...  # one run's figures, no anchor
    .venv/bin/python benchmarks/bench_joint.py --measure --compare --set ...  # and both joint stages on its EM

``--compare`` runs joints/robust-svd (joint.toml's parameters) and joints/articulated-lm on the run's
EM motions, CSPs, labels and images, one after the other in this process, and prints each one's
centre, line and axis errors and CPU seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kinehull.pipeline import load_pipeline
from kinehull.registry import load_registry
from kinehull.runner import RunResult, run_pipeline
from kinehull.stage import Context, Slot
from kinehull_plugins.evaluation.articulated import joint_error
from kinehull_plugins.evaluation.plugin import studio_truth
from kinehull_plugins.studio.body import HINGE_NAMES, JOINT_NAMES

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


#: The joint stages ``--compare`` runs on one EM result: joint.toml's robust solve, and the refinement from it.
COMPARED = {
    "robust-svd": Slot(plugin="robust-svd", rank_tol=0.15),
    "articulated-lm": Slot(plugin="articulated-lm"),
    "articulated-lm, centroid centre": Slot(plugin="articulated-lm", hinge_radius_m=0.0),
}


def compare(result: RunResult) -> dict:
    """Each of ``COMPARED`` on the run's EM output: centre / line mm, axis deg, CPU s (this process)."""
    registry = load_registry()

    def make(kind: str, slot: Slot):  # type: ignore[no-untyped-def]
        stage = registry.get(kind, slot.plugin)
        return stage(stage.Params.model_validate(slot.params))

    def unused(*args: object) -> None:
        raise AssertionError("not used")

    given = {
        "motions": result.output("em", "motions"),
        "points": result.output("csp", "points"),
        "segmentation": result.output("em", "segmentation"),
        "sequence": result.output("source", "sequence"),
    }
    truth = studio_truth(result.output("source", "ground_truth"))  # type: ignore[arg-type]
    name = truth.exercise_joint
    assert name is not None
    k = JOINT_NAMES.index(name)
    true_axis = truth.hinge_axes[0, HINGE_NAMES.index(name)] if name in HINGE_NAMES else None
    out = {}
    for label, slot in COMPARED.items():
        ctx = Context("joint", Path(tempfile.mkdtemp()), unused, lambda *a: None, unused, make)
        stage = make("joints", slot)
        t = time.process_time()
        joint = stage.run(ctx, **{p: a for p, a in given.items() if p in stage.inputs})["joints"].joints[0]
        cpu = time.process_time() - t
        e = joint_error(joint.centre, joint.axis, truth.joint_centres[0, k], true_axis)
        axis = np.nan if e.axis_deg is None else round(e.axis_deg, 2)
        out[label] = {"centre_mm": round(e.centre_mm, 2), "line_mm": round(e.line_mm, 2), "axis_deg": axis}
        out[label]["cpu_s"] = round(cpu, 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="pipeline override, repeatable")
    ap.add_argument("--measure", action="store_true", help="one run's figures only (no anchor run)")
    ap.add_argument("--compare", action="store_true", help="with --measure: both joint stages on the run's EM")
    args = ap.parse_args()
    if args.measure:
        overrides = [*(QUICK if args.quick else FULL), *args.overrides]
        if not args.compare:
            print(" ".join(args.overrides), measure(overrides), flush=True)
            return
        result = run(overrides)
        print(" ".join(args.overrides), {**figures(result), "run": str(result.out_dir)}, flush=True)
        for label, figs in compare(result).items():
            print(f"  {label:31s} {figs}", flush=True)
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
