"""The EM loop's convergence on the body model's exercise captures: iterations to the fixed point,
the joint (centre mm, hinge axis deg), the segmentation (right %, neither %) and the EM's CPU
seconds, for the tree checked out here against another (``--base``, a git revision), on the same
capture in the same run, interleaved case by case.

    .venv/bin/python benchmarks/bench_em_convergence.py --joints right_shoulder --noisy   # the noisy body model's miss
    .venv/bin/python benchmarks/bench_em_convergence.py --joints left_shoulder left_elbow --seeds 0 1 --noisy --clean
    .venv/bin/python benchmarks/bench_em_convergence.py --quick   # rows(): right shoulder, noisy, seed 0, RULES

Each case is one exercise capture of the body model's acquisition (``pipelines/body_model.toml``:
8 cameras, 320x240, 20 frames, light none; capture seed ``16 * seed + i`` as
``studio.acquisition.acquisition_specs`` gives exercise i of acquisition ``seed``, so seed 0 is the
body model's own capture), its CSPs as the body model's (``body_model.toml``'s colour filter), the
frames the body model leaves out of EM left out here too (``keep_share``), then
``pipelines/joint.toml``'s EM (the body model's: the same slots), joint and evaluation. Noisy:
1 px boundary jitter, image noise 3 (the body model's noisy settings). The capture's source, CSPs
and initial segmentation are computed once, by this tree, recorded, and read back by both trees'
EM runs (each in a fresh process; the base tree's with ``PYTHONPATH`` set to its sources). CPU
seconds are the EM node's (``time.process_time``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from bench_clustering import NodeClock  # benchmarks/ is on the path (script or run_all)

from kinehull.pipeline import apply_overrides, build_pipeline, read_pipeline_file
from kinehull.recording.mcap_store import read_run
from kinehull.registry import load_registry
from kinehull.runner import RunError, run_pipeline
from kinehull_plugins.model.assemble import informative_frames
from kinehull_plugins.model.plugin import MOVING, FromExercisesParams, exercise_subset
from kinehull_plugins.studio.acquisition import CAPTURE_NAMES, SEED_STRIDE

ROOT = Path(__file__).resolve().parents[1]
JOINT_PIPELINE = ROOT / "pipelines" / "joint.toml"
BODY_MODEL_PIPELINE = ROOT / "pipelines" / "body_model.toml"
NOISY = ["source.noise.boundary_jitter_px=1", "source.noise.image_sigma=3"]
CAPTURE = ("source", "csp", "init")
FIGURES = {
    "centre_mm": "joint_centre_error_mm",
    "axis_deg": "joint_axis_error_deg",
    "right_pct": "segmentation_right_pct",
    "neither_pct": "neither_pct",
}


def body_model_csp() -> list[str]:
    """The body model's CSP settings (``pipelines/body_model.toml``'s ``csp`` slot) as overrides of
    the joint pipeline's CSP node, so that the captures are the body model's whatever joint.toml sets."""
    slot = read_pipeline_file(BODY_MODEL_PIPELINE)["nodes"]["model"]["params"].get("csp", {})
    return [f"csp.{k}={v}" for k, v in slot.items() if k != "plugin"]


def capture_overrides(joint: str, seed: int, noisy: bool) -> list[str]:
    """The joint pipeline's source set to exercise ``joint`` of the body model's acquisition ``seed``,
    its CSPs as the body model's."""
    capture_seed = seed * SEED_STRIDE + CAPTURE_NAMES.index(joint)
    source = [f"source.motion=exercise:{joint}", "source.frames=20", "source.light=none", f"source.seed={capture_seed}"]
    return [*source, *(NOISY if noisy else []), *body_model_csp()]


def record_capture(joint: str, seed: int, noisy: bool, out: Path) -> list[str]:
    """Run the source, CSPs and initial segmentation into ``out`` (its ``run.mcap`` holds them, the
    frames the body model would leave out of EM removed); the names of the frames left out."""
    reg = load_registry()
    raw = read_pipeline_file(JOINT_PIPELINE)
    apply_overrides(raw, capture_overrides(joint, seed, noisy), reg.parameter_names)
    head = build_pipeline({**raw, "nodes": {k: v for k, v in raw["nodes"].items() if k in CAPTURE}}, reg)
    first = run_pipeline(head, out.with_name("whole"), reg, log=lambda s: None)
    outs = {k: dict(first.nodes[k].outputs) for k in CAPTURE}
    points, sequence, seg = outs["csp"]["points"], outs["source"]["sequence"], outs["init"]["segmentation"]
    keep = informative_frames(seg.counts()[:, MOVING], FromExercisesParams().keep_share)  # type: ignore[union-attr]
    gone = [points.frame_names[k] for k in np.flatnonzero(~keep)]  # type: ignore[union-attr]
    if gone:
        pts, seq, sub = exercise_subset(points, sequence, seg, np.flatnonzero(keep))  # type: ignore[arg-type]
        outs["csp"]["points"], outs["source"]["sequence"], outs["init"]["segmentation"] = pts, seq, sub
    run_pipeline(head, out, reg, preloaded=outs, log=lambda s: None)  # recorded for every EM run to read
    return gone


def em_figures(capture_run: Path, overrides: list[str]) -> dict:
    """``pipelines/joint.toml`` with ``overrides``, its capture nodes read from ``capture_run``'s
    recording (``record_capture``): the EM's figures and those of the joint it gives."""
    reg = load_registry()
    rec = read_run(capture_run / "run.mcap")
    preloaded = {
        n: {port: None if v is None else rec.output(n, port) for port, v in rec.nodes[n]["outputs"].items()}
        for n in CAPTURE
    }
    raw = read_pipeline_file(JOINT_PIPELINE)
    apply_overrides(raw, overrides, reg.parameter_names, reg.slot_defaults)
    clock = NodeClock()
    out = Path(tempfile.mkdtemp()) / "run"
    try:
        result = run_pipeline(build_pipeline(raw, reg), out, reg, preloaded=preloaded, log=clock)
    except RunError as exc:
        return {"error": str(exc).splitlines()[0], "em_cpu_s": clock.cpu_s.get("em", float("nan"))}
    m = result.output("evaluate", "metrics").scalars  # type: ignore[union-attr]
    conv = result.output("em", "convergence")
    row = {k: round(float(m[v]), 2) for k, v in FIGURES.items() if v in m}
    row.update(
        {
            "iterations": int(conv.scalars["iterations"]),  # type: ignore[union-attr]
            "fixed_point": bool(conv.scalars["converged"]) and int(conv.scalars["changed_last"]) == 0,  # type: ignore[union-attr]
            "changed": conv.arrays["changed"].tolist(),  # type: ignore[union-attr]
            "em_cpu_s": round(clock.cpu_s["em"], 1),
            "run": str(out),
        }
    )
    return row


def tree_of(rev: str) -> Path:
    """The sources of ``rev`` (``git archive`` of framework/ and plugins/ under /tmp, made once per
    commit: a name like HEAD is resolved first, or its cache would outlive the commit it named)."""
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    path = Path(tempfile.gettempdir()) / f"kinehull-base-{commit}"
    if not path.exists():
        path.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", rev, "framework", "plugins"], check=True, capture_output=True
        )
        subprocess.run(["tar", "-x", "-C", str(path)], input=archive.stdout, check=True)
    return path


def em_figures_in(tree: Path | None, capture_run: Path, overrides: list[str]) -> dict:
    """``em_figures`` run by the sources of ``tree`` (None: this one) in a fresh process."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join(str(tree / d) for d in ("framework", "plugins"))
    cmd = [sys.executable, __file__, "--em-only", str(capture_run), "--overrides", json.dumps(overrides)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {"error": done.stderr.strip().splitlines()[-1:]}


def case_rows(
    joint: str, seed: int, noisy: bool, base: str | None, overrides: list[str], new_overrides: list[str]
) -> Iterator[dict]:
    """One capture, the EM of the base tree (when given) and of this one on it, a row each."""
    where = Path(tempfile.mkdtemp()) / "run"
    gone = record_capture(joint, seed, noisy, where)
    case = {"joint": joint, "seed": seed, "noisy": noisy, "left_out": len(gone)}
    if base is not None:
        yield {**case, "tree": base, **em_figures_in(tree_of(base), where, overrides)}
    yield {**case, "tree": "this", **em_figures_in(None, where, [*overrides, *new_overrides])}


#: The two opt-in convergence rules together (docs/em_convergence.md).
RULES = ["em.keep_share=0.01", "em.max_part_changes=2", "em.cycle_share=0"]


def rows(quick: bool) -> list[dict]:
    found = list(case_rows("right_shoulder", 0, True, "c3d9d62", [], RULES))
    base, new = found[0], found[-1]
    return [
        {
            "stage": "segmentation/em",
            "size": "right_shoulder exercise, noisy, 20 frames, 320x240, 8 cameras",
            "time_s": new.get("em_cpu_s", float("nan")),
            "anchor": "c3d9d62",
            "anchor_time_s": base.get("em_cpu_s", float("nan")),
            "ratio": base.get("em_cpu_s", float("nan")) / new.get("em_cpu_s", float("nan")),
            "note": f"iterations {base.get('iterations')} -> {new.get('iterations')}",
        }
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--joints", nargs="+", default=["right_shoulder"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--noisy", action="store_true")
    ap.add_argument("--clean", action="store_true", help="the noise-free captures too (the default without --noisy)")
    ap.add_argument("--base", default="c3d9d62", help="git revision to compare with ('' : none)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="override for both trees")
    ap.add_argument("--new", dest="new_overrides", action="append", default=[], help="override for this tree only")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--em-only", help=argparse.SUPPRESS)
    ap.add_argument("--overrides", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.em_only:
        print(json.dumps(em_figures(Path(args.em_only), json.loads(args.overrides))), flush=True)
        return
    if args.quick:
        for r in rows(True):
            print(r)
        return
    noise = [True] * args.noisy + [False] * (args.clean or not args.noisy)
    for joint in args.joints:
        for seed in args.seeds:
            for noisy in noise:
                for r in case_rows(joint, seed, noisy, args.base or None, args.overrides, args.new_overrides):
                    print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
