"""The body model (pipelines/body_model.toml) on the studio acquisition: time per exercise and in all,
and the model's accuracy, with EM and with EM replaced by the studio's truth (``studio-truth``).

    .venv/bin/python benchmarks/bench_body_model.py                     # 8 cameras 320x240, 20 frames
    .venv/bin/python benchmarks/bench_body_model.py --frames 16 --size 320x240 --variants em studio-truth
    .venv/bin/python benchmarks/bench_body_model.py --variants em \
        --set source.noise.boundary_jitter_px=1 --set source.noise.image_sigma=3   # the noisy settings

rows(quick): the studio-truth variant at 160x120, 6 frames (the anchor is the same run: no older
builder to compare with); the full rows put EM against the studio-truth anchor, ratio < 1 being
EM's cost.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kinehull.artifacts import Metrics
from kinehull.pipeline import load_pipeline
from kinehull.recording.mcap_store import read_run
from kinehull.registry import load_registry
from kinehull.runner import run_pipeline

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "body_model.toml"


def run_model(frames: int, size: str, variant: str, extra: list[str] | None = None) -> dict:
    """One run of the body-model pipeline (``extra``: more overrides); its node times, per-exercise
    seconds, the model node's peak memory and metrics."""
    w, h = size.split("x")
    overrides = [f"source.frames={frames}", f"source.width={w}", f"source.height={h}", *(extra or [])]
    if variant != "em":
        # the true motions are not refined against the images (pipelines/body_model.toml)
        overrides += [f"model.segmentation.plugin={variant}", "model.joints.plugin=robust-svd"]
    registry = load_registry()
    pipeline, _ = load_pipeline(PIPELINE, registry, overrides)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_pipeline(pipeline, Path(tmp) / "run", registry, log=lambda s: None, progress=lambda *a: None)
        total = time.perf_counter() - t0
        timing = read_run(Path(tmp) / "run" / "run.mcap").iterations("model", "timing")
    metrics = result.output("evaluate", "metrics")
    return {
        "total_s": total,
        "model_s": result.nodes["model"].wall_s,
        "model_peak_mb": result.nodes["model"].peak_mb,
        "exercise_s": [m.scalars["seconds"] for m in timing],  # type: ignore[attr-defined]
        "em": [em_outcome(m) for m in timing],  # type: ignore[arg-type]
        "scalars": metrics.scalars,  # type: ignore[union-attr]
        "table": metrics.meta.get("table", ""),  # type: ignore[union-attr]
    }


def em_outcome(timing: Metrics) -> str:
    """One exercise's EM in a few words: ``left_elbow 3 FP [52, 4, 0]``: iterations, ``FP`` (a fixed
    point), ``2c`` (stopped within tolerance) or ``-`` (neither), the CSPs that changed part per iteration."""
    s = timing.scalars
    if not s.get("em_iterations"):
        return f"{timing.meta['exercise']} (no EM)"
    how = "2c" if s.get("em_within_tolerance") else "FP" if s.get("em_converged") else "-"
    changed = timing.arrays.get("em_changed", np.zeros(0, dtype=np.int64)).tolist()
    return f"{timing.meta['exercise']} {int(s['em_iterations'])} {how} {changed}"


def rows_of(runs: dict[str, dict], frames: int, size: str) -> list[dict]:
    """Benchmark rows of the runs of ``run_model`` by variant, anchored on the studio-truth one (or the first)."""
    anchor = runs.get("studio-truth", next(iter(runs.values())))
    anchor_name = "studio-truth" if "studio-truth" in runs else next(iter(runs))
    out = []
    for v, r in runs.items():
        for stage, key in (("body_model pipeline", "total_s"), ("model/from-exercises", "model_s")):
            out.append(
                {
                    "stage": f"{stage} ({v})",
                    "size": f"8 cams {size}, 9 x {frames} frames",
                    "time_s": r[key],
                    "anchor": f"{stage} ({anchor_name})",
                    "anchor_time_s": anchor[key],
                    "ratio": anchor[key] / r[key],
                }
            )
        med, anchor_med = float(np.median(r["exercise_s"])), float(np.median(anchor["exercise_s"]))
        out.append(
            {
                "stage": f"one exercise, median ({v})",
                "size": f"8 cams {size}, {frames} frames",
                "time_s": med,
                "anchor": f"one exercise, median ({anchor_name})",
                "anchor_time_s": anchor_med,
                "ratio": anchor_med / med,
            }
        )
    return out


def rows(quick: bool) -> list[dict]:
    frames, size, variants = (6, "160x120", ["studio-truth"]) if quick else (20, "320x240", ["studio-truth", "em"])
    return rows_of({v: run_model(frames, size, v) for v in variants}, frames, size)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--variants", nargs="+", default=["studio-truth", "em"], help="em and/or studio-truth")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="pipeline override, repeatable")
    args = ap.parse_args()
    runs = {}
    for v in args.variants:
        runs[v] = r = run_model(args.frames, args.size, v, args.overrides)
        per = ", ".join(f"{s:.1f}" for s in r["exercise_s"])
        print(
            f"\n{v}: {args.size}, {args.frames} frames {' '.join(args.overrides)}: {r['total_s']:.1f} s in all, "
            f"model {r['model_s']:.1f} s, model peak {r['model_peak_mb']:.0f} MB"
        )
        print(f"  per exercise (s): {per}")
        print(f"  EM per exercise: {', '.join(r['em'])}")
        print(r["table"])
    print(f"\n{'stage':<44} {'size':<28} {'time s':>8} {'anchor s':>9} {'ratio':>6}")
    for row in rows_of(runs, args.frames, args.size):
        print(
            f"{row['stage']:<44} {row['size']:<28} {row['time_s']:8.2f} {row['anchor_time_s']:9.2f} {row['ratio']:6.2f}"
        )


if __name__ == "__main__":
    main()
