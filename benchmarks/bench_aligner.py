"""Benchmark of align_pair: time and accuracy per frame pair, variants against the default.

Scene: the analytic ellipsoid 'person' (kinehull_plugins.studio.analytic), 8 ring cameras, a
known motion of ~4 deg / ~4 cm, exact CSPs. Every variant runs on the same pairs in the same
process; ratios are against the default (analytic Jacobian, MINPACK LM, Cauchy loss).

    .venv/bin/python benchmarks/bench_aligner.py                  # 320x240 and 640x480
    .venv/bin/python benchmarks/bench_aligner.py --profile        # plus cProfile of the default
    .venv/bin/python benchmarks/bench_aligner.py --sequence 6     # turntable: strategies + refined hull
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import numpy as np

from kinehull.geometry import rigid
from kinehull_plugins.aligner import CSPSet, FrameImages, align_pair
from kinehull_plugins.studio.analytic import person_cameras, person_scene, turntable_poses

VARIANTS = {
    "default (analytic J, lm, cauchy)": {},
    "numeric J (2-point)": {"jacobian": "numeric"},
    "trf solver": {"method": "trf"},
    "linear loss": {"loss": "linear"},
    "silhouette only": {"error": "silhouette"},
    "1 level, 1 solve": {"levels": 1, "reweights": 1},
}


def make_pairs(width: int, height: int, n_pairs: int, n_csps: int, noise: float):
    scene = person_scene()
    cams = person_cameras(8, width, height)
    rng = np.random.default_rng(0)
    pairs = []
    for k in range(n_pairs):
        M = rigid.from_params(np.concatenate([rng.normal(size=3) * np.radians(3), rng.normal(size=3) * 0.02]))
        frames = []
        for i, pose in enumerate((np.eye(4), M)):
            r = scene.render(cams, pose)
            imgs, masks = r.images, r.masks
            if noise:
                imgs = np.clip(imgs + rng.normal(0, noise, imgs.shape), 0, 255).astype(np.float32)
            csps = CSPSet(*scene.visible_points(cams, pose, n=n_csps, seed=100 * k + i))
            frames.append((FrameImages(cams, imgs, masks, f"{k}.{i}"), csps))
        pairs.append((frames, M))
    return pairs


def run(pairs, kw, repeat: int):
    """Mean best-of-``repeat`` seconds per pair, max rotation (deg) and translation (mm) errors, mean nfev."""
    times, rot, mm, nfev = [], [], [], []
    for ((f1, c1), (f2, c2)), M_true in pairs:
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            M, info = align_pair(c1, f1, c2, f2, **kw)
            best = min(best, time.perf_counter() - t)
        r, tr = rigid.motion_error(M, M_true)
        times.append(best)
        rot.append(r)
        mm.append(tr * 1000)
        nfev.append(info.nfev)
    return np.mean(times), np.max(rot), np.max(mm), np.mean(nfev)


def sequence_report(n_frames: int, width: int, height: int, noise: float) -> None:
    """Per-frame errors of every strategy on a turntable, and refined vs single-frame hull IoU."""
    from kinehull_plugins.aligner import STRATEGIES, align_sequence
    from kinehull_plugins.evaluation import motion_errors, occupancy_from_inside, volume_iou
    from kinehull_plugins.hull.carving import Grid, carve
    from kinehull_plugins.hull.refined import refined_hull, virtual_cameras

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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="320x240,640x480")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--csps", type=int, default=800, help="surface samples per frame (about 90%% kept)")
    ap.add_argument("--noise", type=float, default=0.0, help="image noise sigma, colour units")
    ap.add_argument("--repeat", type=int, default=1, help="best of N timings per pair")
    ap.add_argument("--variants", default="all", help="comma-separated substrings of variant names, or all")
    ap.add_argument("--profile", action="store_true", help="cProfile the default variant on the first pair")
    ap.add_argument("--sequence", type=int, default=0, help="only the turntable report, with this many frames")
    args = ap.parse_args()
    if args.sequence:
        w, h = (int(x) for x in args.sizes.split(",")[0].split("x"))
        sequence_report(args.sequence, w, h, args.noise)
        return
    chosen = {
        k: v for k, v in VARIANTS.items() if args.variants == "all" or any(s in k for s in args.variants.split(","))
    }
    chosen = {"default (analytic J, lm, cauchy)": {}, **chosen}
    for size in args.sizes.split(","):
        w, h = (int(x) for x in size.split("x"))
        t = time.perf_counter()
        pairs = make_pairs(w, h, args.pairs, args.csps, args.noise)
        n = len(pairs[0][0][0][1])
        setup = time.perf_counter() - t
        print(f"\n{w}x{h}: {args.pairs} pairs, ~{n} CSPs per frame, 8 cameras (scene setup {setup:.1f} s)")
        print(f"{'variant':36s} {'s/pair':>8s} {'ratio':>6s} {'nfev':>6s} {'max deg':>8s} {'max mm':>7s}")
        base = None
        for name, kw in chosen.items():
            sec, rot, mm, nfev = run(pairs, kw, args.repeat)
            base = base or sec
            print(f"{name:36s} {sec:8.3f} {sec / base:6.2f} {nfev:6.0f} {rot:8.3f} {mm:7.2f}")
        if args.profile:
            (f1, c1), (f2, c2) = pairs[0][0]
            prof = cProfile.Profile()
            prof.enable()
            align_pair(c1, f1, c2, f2)
            prof.disable()
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(10)
            print("\n".join(line for line in s.getvalue().splitlines() if line.strip())[:3000])


if __name__ == "__main__":
    main()
