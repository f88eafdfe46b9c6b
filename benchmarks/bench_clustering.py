"""The motion-clustering initializer against the dominant-motion one on the same studio exercises:
wall time of the initializer node (anchor: dominant-motion) and how well each finds the moving part.

    .venv/bin/python benchmarks/bench_clustering.py                  # the 8 joints, seed 0
    .venv/bin/python benchmarks/bench_clustering.py --quick          # the left elbow only
    .venv/bin/python benchmarks/bench_clustering.py --seeds 0 1 2 --joints left_elbow left_knee
    .venv/bin/python benchmarks/bench_clustering.py --em --seeds 0 1 2   # the EM from each: the joint table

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
import time
from pathlib import Path

import numpy as np

from kinehull.artifacts import GroundTruth, Segmentation, SurfacePoints
from kinehull.pipeline import apply_overrides, build_pipeline, read_pipeline_file
from kinehull.recording.mcap_store import read_run
from kinehull.registry import load_registry
from kinehull.runner import RunError, RunResult, run_pipeline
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
    return label_scores(
        joint,
        result.output("source", "ground_truth"),
        result.output("csp", "points"),
        result.output("init", "segmentation"),
    )


def label_scores(joint: str, gt: GroundTruth, points: SurfacePoints, seg: Segmentation) -> dict[str, float]:
    """``scores`` of a segmentation ``seg`` of ``points``, against the studio's truth ``gt``."""
    truth = true_csp_parts(gt, points)
    moving = np.isin(np.concatenate(truth), moved_parts(joint))
    known = np.concatenate(truth) >= 0
    lab = np.concatenate(seg.labels)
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


JOINT_PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "joint.toml"
CAPTURE = ("source", "csp")
INIT = (*CAPTURE, "init")


class NodeClock:
    """A runner ``log`` that keeps each node's CPU seconds, from its "running" line to its "done" line."""

    def __init__(self) -> None:
        self.cpu_s: dict[str, float] = {}
        self._node: str | None = None
        self._start = 0.0

    def __call__(self, line: str) -> None:
        if line.startswith("node '") and line.endswith(": running"):
            self._node, self._start = line.split("'")[1], time.process_time()
        elif self._node is not None and line.lstrip().startswith("done in"):
            self.cpu_s[self._node] = time.process_time() - self._start
            self._node = None


def joint_run(
    joint: str, plugin: str, seed: int, nodes: tuple[str, ...] | None, preloaded: dict
) -> tuple[RunResult | None, NodeClock, str, Path]:
    """``pipelines/joint.toml`` (only ``nodes`` of it where given) on ``exercise:<joint>``: the
    result (None where a node failed), the nodes' CPU times, the first line of the error and the
    run's folder (its ``run.mcap`` holds the outputs of the nodes that finished)."""
    reg = load_registry()
    raw = read_pipeline_file(JOINT_PIPELINE)
    apply_overrides(
        raw, [f"source.motion=exercise:{joint}", f"init.plugin={plugin}", f"pipeline.seed={seed}"], reg.parameter_names
    )
    if nodes is not None:
        raw["nodes"] = {k: v for k, v in raw["nodes"].items() if k in nodes}
    clock = NodeClock()
    out = Path(tempfile.mkdtemp()) / "run"
    try:
        result = run_pipeline(build_pipeline(raw, reg), out, reg, preloaded=preloaded, log=clock)
    except RunError as exc:
        return None, clock, str(exc).splitlines()[0], out
    return result, clock, "", out


def em_row(joint: str, plugin: str, seed: int, capture: dict, em: bool = True) -> dict:
    """One initialiser run on the cached ``capture`` (source and csp outputs) and the EM from it
    (if ``em``), in one pipeline run; where the EM fails, the initialiser's labels are read back
    from the run's recording."""
    run, clock, error, out = joint_run(joint, plugin, seed, None if em else INIT, capture)
    row: dict = {"joint": joint, "init": plugin, "seed": seed, "init_cpu_s": clock.cpu_s.get("init", float("nan"))}
    if "init" not in clock.cpu_s:
        return {**row, "accepted": False, "error": error}
    gt, points = capture["source"]["ground_truth"], capture["csp"]["points"]
    seg = (
        run.output("init", "segmentation")
        if run is not None
        else read_run(out / "run.mcap").output("init", "segmentation")
    )
    row.update({"accepted": True, **label_scores(joint, gt, points, seg)})
    if not em:
        return row
    row["em_cpu_s"] = clock.cpu_s.get("em", float("nan"))
    if run is None:
        return {**row, "error": error}
    m = run.output("evaluate", "metrics").scalars
    conv = run.output("em", "convergence").scalars
    row.update(
        {
            "centre_mm": float(m["joint_centre_error_mm"]),
            "axis_deg": float(m.get("joint_axis_error_deg", float("nan"))),
            "iterations": int(conv["iterations"]),
            "converged": bool(conv["converged"]),
        }
    )
    return row


def em_rows(joints: list[str], seeds: tuple[int, ...], anchor_em: bool = True):
    """Per joint the dominant-motion row (seed 0; its EM if ``anchor_em``), then per seed a
    motion-clustering row of every joint (``em_row``), so that an interrupted run has the first
    seed of every joint."""
    captures = {}
    for joint in joints:
        cap, _, error, _ = joint_run(joint, "dominant-motion", 0, CAPTURE, {})
        if cap is None:
            raise RuntimeError(error)
        captures[joint] = {k: cap.nodes[k].outputs for k in CAPTURE}
        yield em_row(joint, "dominant-motion", 0, captures[joint], anchor_em)
    for seed in seeds:
        for joint in joints:
            yield em_row(joint, "motion-clustering", seed, captures[joint])


EM_COLUMNS = ("joint", "init", "seed", "recall", "precision", "accepted", "init_cpu_s", "centre_mm", "axis_deg")


def em_line(row: dict) -> str:
    """A markdown table row of ``em_row``'s dict."""
    cells = [f"{row[k]:.2f}" if isinstance(row.get(k), float) else str(row.get(k, "")) for k in EM_COLUMNS]
    its = f"{row['iterations']}{'' if row['converged'] else ' (not converged)'}" if "iterations" in row else ""
    return "| " + " | ".join([*cells, its, f"{row.get('em_cpu_s', float('nan')):.1f}", row.get("error", "")]) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--joints", nargs="+", choices=JOINT_NAMES)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--em", action="store_true", help="the EM from each initialiser (pipelines/joint.toml)")
    ap.add_argument("--no-anchor-em", action="store_true", help="--em: the dominant-motion initialiser only, no EM")
    args = ap.parse_args()
    if args.em:
        print("| " + " | ".join([*EM_COLUMNS, "iterations", "em_cpu_s", "error"]) + " |", flush=True)
        for r in em_rows(list(args.joints or JOINT_NAMES), tuple(args.seeds), not args.no_anchor_em):
            print(em_line(r), flush=True)
        return
    for row in rows(args.quick, args.joints, tuple(args.seeds)):
        print(" | ".join(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}" for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
