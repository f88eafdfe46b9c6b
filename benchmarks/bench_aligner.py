"""Benchmark of the aligner: time and accuracy per frame pair and for the rigid_sfs pipeline,
against the implementation it replaced (the anchor), measured in the same run.

The anchor is the aligner of commit ANCHOR_COMMIT (MINPACK LM through scipy, every residual row
and a full Jacobian per evaluation). It is not kept in the tree: ``anchor_tree`` extracts that
commit's framework/, plugins/ and pipelines/ with ``git archive`` into a cache folder (no git state
is touched), and both implementations are timed by the same worker function in subprocesses whose
PYTHONPATH points at one tree or the other, alternating round by round, on the same inputs (saved
once to an .npz). Wall time and CPU time (process_time, less hurt by a shared machine) are both
reported; ratios are anchor / new (> 1: faster), medians over rounds.

    .venv/bin/python benchmarks/bench_aligner.py            # full: 6 pairs x 3 rounds, 25-frame pipeline
    .venv/bin/python benchmarks/bench_aligner.py --quick    # 3 pairs x 2 rounds, 8-frame pipeline
    .venv/bin/python benchmarks/bench_aligner.py --profile  # cProfile of the new align_pair on one pair
    .venv/bin/python benchmarks/bench_aligner.py --sequence 6   # turntable: strategies + refined hull

Scene of the pair rows: the analytic ellipsoid 'person' (kinehull_plugins.studio.analytic), 8 ring
cameras at 320x240, random motions of ~3 deg / ~2 cm, exact CSPs (~1500 per frame, as the pipeline's max_points).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ANCHOR_COMMIT = "4523a9a"  # the last commit with aligner/error.py and scipy's MINPACK solver
PIPELINE = ROOT / "pipelines" / "rigid_sfs.toml"


# ------------------------------------------------------------------ trees and subprocess workers
def anchor_tree(commit: str = ANCHOR_COMMIT) -> Path:
    """framework/, plugins/ and pipelines/ of ``commit``, extracted once into the temp folder."""
    dest = Path(tempfile.gettempdir()) / f"kinehull-anchor-{commit}"
    if not (dest / "plugins").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", commit, "framework", "plugins", "pipelines"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def _worker(tree: Path, *args: str) -> dict:
    """Run this file's ``--worker`` mode with ``tree``'s packages first on the path; its JSON result."""
    env = {**os.environ, "PYTHONPATH": f"{tree / 'framework'}{os.pathsep}{tree / 'plugins'}"}
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", *args],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def make_pairs(path: Path, n_pairs: int, width: int = 320, height: int = 240, n_csps: int = 1600) -> None:
    """Render ``n_pairs`` frame pairs of the analytic scene with known motions into an .npz."""
    from kinehull.geometry import rigid
    from kinehull_plugins.studio.analytic import person_cameras, person_scene

    scene = person_scene()
    cams = person_cameras(8, width, height)
    rng = np.random.default_rng(0)
    arrays: dict[str, np.ndarray] = {
        "K": np.stack([c.K for c in cams]),
        "R": np.stack([c.R for c in cams]),
        "T": np.stack([c.T for c in cams]),
        "dist": np.stack([c.dist for c in cams]),
        "size": np.array([width, height]),
    }
    for k in range(n_pairs):
        M = rigid.from_params(np.concatenate([rng.normal(size=3) * np.radians(3), rng.normal(size=3) * 0.02]))
        arrays[f"truth{k}"] = M
        for i, pose in enumerate((np.eye(4), M)):
            r = scene.render(cams, pose)
            pos, col, vis = scene.visible_points(cams, pose, n=n_csps, seed=100 * k + i)
            arrays.update({f"img{k}_{i}": r.images, f"mask{k}_{i}": r.masks})
            arrays.update({f"pos{k}_{i}": pos, f"col{k}_{i}": col, f"vis{k}_{i}": vis})
    np.savez(path, **arrays)


def time_pairs(npz: str) -> dict:
    """Worker: align every pair of ``npz`` with the default ``align_pair`` of whichever tree is on
    the path (the names used exist in both). Seconds, CPU seconds and errors per pair."""
    from threadpoolctl import threadpool_limits

    from kinehull.geometry import rigid
    from kinehull.geometry.camera import Camera
    from kinehull_plugins.aligner import CSPSet, FrameImages, align_pair

    d = np.load(npz)
    w, h = (int(v) for v in d["size"])
    cams = [Camera(f"{j:02d}", w, h, d["K"][j], d["R"][j], d["T"][j], d["dist"][j]) for j in range(len(d["K"]))]
    out: dict[str, list] = {"wall": [], "cpu": [], "deg": [], "mm": [], "n_csps": []}
    k = 0
    # One BLAS thread for both trees, as in a pipeline run on 2 cores (kinehull.threads).
    with threadpool_limits(limits=1, user_api="blas"):
        while f"truth{k}" in d:
            frames = [FrameImages(cams, d[f"img{k}_{i}"], d[f"mask{k}_{i}"], f"{k}.{i}") for i in (0, 1)]
            csps = [CSPSet(d[f"pos{k}_{i}"], d[f"col{k}_{i}"], d[f"vis{k}_{i}"]) for i in (0, 1)]
            t, c = time.perf_counter(), time.process_time()
            M, _ = align_pair(csps[0], frames[0], csps[1], frames[1])
            out["wall"].append(time.perf_counter() - t)
            out["cpu"].append(time.process_time() - c)
            rot, trans = rigid.motion_error(M, d[f"truth{k}"])
            out["deg"].append(float(rot))
            out["mm"].append(float(trans) * 1000)
            out["n_csps"].append(len(csps[0]))
            k += 1
    return out


def time_pipeline(frames: str, out_dir: str) -> dict:
    """Worker: run pipelines/rigid_sfs.toml (this checkout's file) with ``frames`` frames turning
    14.4 deg per frame (the 25-frame default's step, so a shorter run has the same pairs); each
    node's wall and the evaluator's metrics."""
    from kinehull.pipeline import load_pipeline
    from kinehull.registry import load_registry
    from kinehull.runner import run_pipeline

    registry = load_registry()
    overrides = [f"source.frames={frames}", f"source.motion=turntable:{360 / 25}"]
    pipeline, _ = load_pipeline(PIPELINE, registry, overrides)
    result = run_pipeline(pipeline, Path(out_dir), registry, log=lambda s: None)
    metrics = result.output("evaluate", "metrics").scalars  # type: ignore[union-attr]
    return {"nodes": {n: node.wall_s for n, node in result.nodes.items()}, "metrics": dict(metrics)}


# ----------------------------------------------------------------------------------------- rows
def pair_rows(n_pairs: int, rounds: int) -> list[dict]:
    new_tree, old_tree = ROOT, anchor_tree()
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "pairs.npz"
        make_pairs(npz, n_pairs)
        runs: dict[str, list[dict]] = {"new": [], "anchor": []}
        for _ in range(rounds):  # alternate, so both see the same machine load
            runs["anchor"].append(_worker(old_tree, "pairs", str(npz)))
            runs["new"].append(_worker(new_tree, "pairs", str(npz)))

    def per_pair(which: str, key: str) -> float:
        """Median over rounds of the mean over pairs."""
        return float(np.median([np.mean(r[key]) for r in runs[which]]))

    new, old = runs["new"][0], runs["anchor"][0]
    n = int(np.mean(new["n_csps"]))
    row = {
        "stage": "alignment (frame pair)",
        "size": f"8 cams 320x240, ~{n} CSPs, {n_pairs} pairs",
        "time_s": per_pair("new", "wall"),
        "anchor": f"scipy MINPACK LM, full rows ({ANCHOR_COMMIT})",
        "anchor_time_s": per_pair("anchor", "wall"),
        "cpu_s": per_pair("new", "cpu"),
        "anchor_cpu_s": per_pair("anchor", "cpu"),
        "max_deg": max(new["deg"]),
        "max_mm": max(new["mm"]),
        "anchor_max_deg": max(old["deg"]),
        "anchor_max_mm": max(old["mm"]),
    }
    row["ratio"] = row["anchor_time_s"] / row["time_s"]
    row["cpu_ratio"] = row["anchor_cpu_s"] / row["cpu_s"]
    return [row]


def pipeline_rows(frames: int) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        old = _worker(anchor_tree(), "pipeline", str(frames), str(Path(tmp) / "anchor"))
        new = _worker(ROOT, "pipeline", str(frames), str(Path(tmp) / "new"))
    m, a = new["metrics"], old["metrics"]
    row = {
        "stage": f"rigid_sfs pipeline ({frames} frames, 14.4 deg/frame)",
        "size": "8 cams 320x240, 1500 CSPs per frame",
        "time_s": sum(new["nodes"].values()),
        "anchor": f"same pipeline at {ANCHOR_COMMIT}",
        "anchor_time_s": sum(old["nodes"].values()),
        "align_s": new["nodes"]["align"],
        "anchor_align_s": old["nodes"]["align"],
    }
    for key, short in (
        ("rotation_error_mean_deg", "mean_deg"),
        ("rotation_error_max_deg", "max_deg"),
        ("translation_error_mean_mm", "mean_mm"),
        ("translation_error_max_mm", "max_mm"),
        ("hull_iou_refined", "iou"),
    ):
        row[short], row[f"anchor_{short}"] = m[key], a[key]
    row["ratio"] = row["anchor_time_s"] / row["time_s"]
    return [row]


def rows(quick: bool) -> list[dict]:
    """Pair rows (3 pairs x 2 rounds quick, 6 x 3 full) and the pipeline row (8 frames quick, 25 full)."""
    return pair_rows(3 if quick else 6, 2 if quick else 3) + pipeline_rows(8 if quick else 25)


def print_rows(table: list[dict]) -> None:
    for r in table:
        print(f"\n{r['stage']}  [{r['size']}]")
        print(
            f"  new {r['time_s']:.3f} s   anchor {r['anchor_time_s']:.3f} s   ratio {r['ratio']:.1f}x  ({r['anchor']})"
        )
        extra = {k: v for k, v in r.items() if k not in ("stage", "size", "time_s", "anchor", "anchor_time_s", "ratio")}
        print("  " + "  ".join(f"{k}={v:.4g}" for k, v in extra.items()))


# ------------------------------------------------------------------------------ other reports
def profile_pair() -> None:
    """cProfile of the new align_pair on one pair, top 15 by own time."""
    import cProfile
    import pstats

    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "pairs.npz"
        make_pairs(npz, 1)
        prof = cProfile.Profile(time.process_time)
        prof.enable()
        time_pairs(str(npz))
        prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(15)


def sequence_report(n_frames: int, width: int, height: int, noise: float) -> None:
    """Per-frame errors of every strategy on a turntable, and refined vs single-frame hull IoU."""
    from kinehull_plugins.aligner import STRATEGIES, CSPSet, FrameImages, align_sequence
    from kinehull_plugins.evaluation import motion_errors, occupancy_from_inside, volume_iou
    from kinehull_plugins.hull.carving import Grid, carve
    from kinehull_plugins.hull.refined import refined_hull, virtual_cameras
    from kinehull_plugins.studio.analytic import person_cameras, person_scene, turntable_poses

    scene = person_scene()
    cams = person_cameras(8, width, height)
    rng = np.random.default_rng(1)
    true = turntable_poses(n_frames, step_deg=8.0, drift=(0.01, 0.006, 0.0))
    frames, csps = [], []
    for k, M in enumerate(true):
        r = scene.render(cams, M)
        imgs, masks = r.images, r.masks
        if noise:
            imgs = np.clip(imgs + rng.normal(0, noise, imgs.shape), 0, 255).astype(np.float32)
        frames.append(FrameImages(cams, imgs, masks, str(k)))
        csps.append(CSPSet(*scene.visible_points(cams, M, n=700, seed=10 + k)))
    print(f"\nturntable {n_frames} frames, 8 deg + (10, 6) mm per frame, {width}x{height}, noise {noise}")
    est = {}
    for strategy in STRATEGIES:
        t = time.perf_counter()
        poses, _ = align_sequence(csps, frames, strategy=strategy)
        rot, mm = motion_errors(poses, true)
        est[strategy] = poses
        print(f"  {strategy:13s} {time.perf_counter() - t:6.1f} s  deg {np.round(rot, 3)}  mm {np.round(mm, 2)}")
    grid = Grid.from_bounds(np.array([[-0.45, -0.3, 0.1], [0.5, 0.3, 1.7]]), 96)
    truth = occupancy_from_inside(grid, scene.inside)
    single = [volume_iou(carve(virtual_cameras(cams, M), list(f.masks), grid), truth) for f, M in zip(frames, true)]
    masks = [list(f.masks) for f in frames]
    ref_est = volume_iou(refined_hull([cams] * n_frames, masks, est["chain+refine"], grid=grid)[0], truth)
    ref_true = volume_iou(refined_hull([cams] * n_frames, masks, true, grid=grid)[0], truth)
    print(
        f"  hull IoU (96^3 grid): single frames {np.round(single, 3)}; refined, estimated poses {ref_est:.3f}; "
        f"refined, true poses {ref_true:.3f}"
    )


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        job, args = sys.argv[2], sys.argv[3:]
        print(json.dumps(time_pairs(*args) if job == "pairs" else time_pipeline(*args)))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer pairs and rounds, an 8-frame pipeline")
    ap.add_argument("--pairs-only", action="store_true", help="skip the pipeline row")
    ap.add_argument("--profile", action="store_true", help="only cProfile the new align_pair on one pair")
    ap.add_argument("--sequence", type=int, default=0, help="only the turntable report, with this many frames")
    ap.add_argument("--noise", type=float, default=0.0, help="image noise sigma for --sequence")
    args = ap.parse_args()
    if args.profile:
        profile_pair()
    elif args.sequence:
        sequence_report(args.sequence, 320, 240, args.noise)
    elif args.pairs_only:
        print_rows(pair_rows(3 if args.quick else 6, 2 if args.quick else 3))
    else:
        print_rows(rows(args.quick))


if __name__ == "__main__":
    main()
