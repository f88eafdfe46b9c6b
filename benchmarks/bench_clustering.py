"""The motion-clustering initializer against the dominant-motion one on the same studio exercises:
wall time of the initializer node (anchor: dominant-motion) and how well each finds the moving part.

    .venv/bin/python benchmarks/bench_clustering.py                  # the 8 joints, seed 0
    .venv/bin/python benchmarks/bench_clustering.py --quick          # the left elbow only
    .venv/bin/python benchmarks/bench_clustering.py --seeds 0 1 2 --joints left_elbow left_knee

8 cameras, 320x240, 20 frames, Lambertian light, the CSP stage's step 2 (``pipelines/joint.toml``'s
capture). Both initializers run on the same capture (the source and CSP nodes are cached, not
timed). ratio = dominant time / clustering time (< 1: clustering is slower). recall: share of the
moving part's CSPs (the exercised joint's subtree, from the studio's part-label images) labelled
"other"; precision: share of the CSPs labelled "other" that are on the moving part; neither: share
of all CSPs labelled N. A failed run gives its error instead.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from kinehull.pipeline import build_pipeline
from kinehull.registry import load_registry
from kinehull.runner import RunError, run_pipeline
from kinehull_plugins.evaluation.articulated import moved_parts
from kinehull_plugins.evaluation.articulated_plugin import true_csp_parts
from kinehull_plugins.studio.body import JOINT_NAMES

SOURCE = {"frames": 20, "width": 320, "height": 240, "cameras": 8, "light": "lambert"}


def pipeline(joint: str, plugin: str, seed: int) -> dict:
    return {
        "pipeline": {"seed": seed},
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": {**SOURCE, "motion": f"exercise:{joint}"}},
            "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
            "init": {
                "kind": "initializer",
                "plugin": plugin,
                "inputs": {"points": "csp.points", "sequence": "source.sequence"},
            },
        },
    }


def scores(joint: str, result) -> dict[str, float]:
    """recall and precision of the moving part (label 1), and the share of N."""
    truth = true_csp_parts(result.output("source", "ground_truth"), result.output("csp", "points"))
    moving = np.isin(np.concatenate(truth), moved_parts(joint))
    known = np.concatenate(truth) >= 0
    lab = np.concatenate(result.output("init", "segmentation").labels)
    other = lab == 1
    return {
        "recall": float((other & known & moving).sum() / max((known & moving).sum(), 1)),
        "precision": float((other & known & moving).sum() / max((other & known).sum(), 1)),
        "neither": float((lab < 0).mean()),
    }


def run_init(joint: str, plugin: str, seed: int) -> tuple[float, dict | str]:
    """(wall seconds of the initializer node, its scores or its error)."""
    reg = load_registry()
    out = Path(tempfile.mkdtemp()) / "run"
    try:
        r = run_pipeline(build_pipeline(pipeline(joint, plugin, seed), reg), out, reg, log=lambda s: None)
    except RunError as exc:
        return float("nan"), str(exc).splitlines()[0]
    return r.nodes["init"].wall_s, scores(joint, r)


def rows(quick: bool, joints: list[str] | None = None, seeds: tuple[int, ...] = (0,)) -> list[dict]:
    out = []
    for joint in joints or (["left_elbow"] if quick else list(JOINT_NAMES)):
        for seed in seeds:
            # Interleaved on the same capture, so that the machine's load hits both alike.
            anchor_s, anchor_scores = run_init(joint, "dominant-motion", seed)
            time_s, found = run_init(joint, "motion-clustering", seed)
            out.append(
                {
                    "stage": "initializer/motion-clustering",
                    "size": f"{joint}, seed {seed}, {SOURCE['frames']} frames, {SOURCE['width']}x{SOURCE['height']}, "
                    f"{SOURCE['cameras']} cameras",
                    "time_s": time_s,
                    "anchor": "initializer/dominant-motion",
                    "anchor_time_s": anchor_s,
                    "ratio": anchor_s / time_s,
                    "scores": found,
                    "anchor_scores": anchor_scores,
                }
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--joints", nargs="+", choices=JOINT_NAMES)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    args = ap.parse_args()
    for row in rows(args.quick, args.joints, tuple(args.seeds)):
        print(" | ".join(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}" for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
