"""CSP extraction (bounding edges + CSPs) per 8-camera studio frame, against the pre-issue-14 extractor.

Rows (``rows(quick)``): one studio frame (the synthetic textured human, clean render) at 320x240 and
640x480, and 8 frames at 320x240 through the run's executor (``csp.plugin.FrameExtractor``, as the
``bounding-edge`` stage sends them) sequentially and with 2 worker processes. The anchor is
``csp.pairwise_reference`` (the numpy per-camera-pair implementation this one replaced), timed in the
same run, interleaved; times are medians. The worker pool is started (and warmed by one map) before it
is timed, as in a run, where one pool serves every stage; its start-up is printed separately.

``--accuracy`` also prints the CSPs' along-ray error against the rendered depth, and how far the new
CSPs are from the reference's; ``--voxels`` voxel carving + surface voxels at matched accuracy on the
analytic sphere (never matched: voxel centres stay ~2 mm off, CSPs ~0.05 mm); ``--profile`` cProfile.

Usage: .venv/bin/python benchmarks/bench_csp.py [--quick] [--accuracy] [--voxels] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pickle
import pstats
import time
from collections.abc import Callable

import numpy as np

from kinehull.artifacts.sequence import FrameViews
from kinehull.executor import make_executor
from kinehull_plugins.csp import bounding_edges, csps_from_edges, extract_csps, extract_voxel_surface_points
from kinehull_plugins.csp import pairwise_reference as ref
from kinehull_plugins.csp.plugin import FrameExtractor
from kinehull_plugins.studio import analytic as A
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec

STAGE = "CSP extraction"
ANCHOR = "pairwise numpy extractor (csp.pairwise_reference)"


def studio(width: int, height: int, frames: int = 1):
    """(cameras, [FrameRender per frame]) of the studio human, clean renders."""
    cap = StudioCapture(StudioSpec(width=width, height=height, n_cameras=8, frames=frames))
    return cap.true_cameras, [cap.render_clean(k) for k in range(frames)]


def reference_csps(cameras, images, masks):
    """The anchor: the old extractor, whole frame."""
    edges = ref.bounding_edges_pairwise_reference(cameras, masks)
    return ref.csps_from_edges_reference(cameras, images, masks, edges)


def medians(fns: dict[str, Callable[[], object]], reps: int) -> dict[str, float]:
    """Median wall time of each function, run interleaved ``reps`` times after one warm-up each."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def row(size: str, time_s: float, anchor_s: float, anchor: str = ANCHOR) -> dict:
    return {
        "stage": STAGE,
        "size": size,
        "time_s": time_s,
        "anchor": anchor,
        "anchor_time_s": anchor_s,
        "ratio": anchor_s / time_s,
    }


def frame_row(width: int, height: int, reps: int) -> dict:
    cams, (fr,) = studio(width, height)
    t = medians(
        {
            "new": lambda: extract_csps(cams, fr.images, fr.masks),
            "ref": lambda: reference_csps(cams, fr.images, fr.masks),
        },
        reps,
    )
    return row(f"8 cams {width}x{height}", t["new"], t["ref"])


def sequence_rows(reps: int, n_frames: int = 8, workers: int = 2) -> list[dict]:
    cams, frames = studio(320, 240, n_frames)
    extractor = FrameExtractor(extract_csps, tuple(cams), ())
    items = [(f"{k:04d}", FrameViews(tuple(f.images), tuple(f.masks))) for k, f in enumerate(frames)]
    sequential = make_executor("sequential")
    pool = make_executor("process", workers)
    t0 = time.perf_counter()
    pool.map(extractor, items[:workers])  # start and warm the workers (imports, compiled-code cache)
    print(f"process pool of {workers}: start + first map {time.perf_counter() - t0:.2f} s (not in the rows)")
    print(
        f"pickled per item: extractor {len(pickle.dumps(extractor)) / 1e3:.1f} kB, "
        f"frame {len(pickle.dumps(items[0])) / 1e6:.2f} MB (its 8 images and masks: "
        f"{items[0][1].nbytes / 1e6:.2f} MB)"
    )
    try:
        t = medians(
            {
                "seq": lambda: sequential.map(extractor, items),
                "pool": lambda: pool.map(extractor, items),
                "ref": lambda: [reference_csps(cams, f.images, f.masks) for f in frames],
            },
            reps,
        )
    finally:
        pool.close()
    size = f"{n_frames} frames 320x240"
    return [
        row(f"{size}, sequential", t["seq"], t["ref"], ANCHOR + ", sequential"),
        row(f"{size}, {workers} workers", t["pool"], t["ref"], ANCHOR + ", sequential"),
        row(f"{size}, {workers} workers", t["pool"], t["seq"], "this extractor, sequential"),
    ]


def rows(quick: bool) -> list[dict]:
    reps = 3 if quick else 7
    return [frame_row(320, 240, reps), frame_row(640, 480, reps)] + sequence_rows(2 if quick else 5)


def accuracy() -> None:
    for w, h in ((320, 240), (640, 480)):
        cams, (fr,) = studio(w, h)
        edges = bounding_edges(cams, fr.masks)
        new = csps_from_edges(cams, fr.images, fr.masks, edges)
        old = reference_csps(cams, fr.images, fr.masks)
        px = edges.samples.inner[edges.nonempty_rays()]
        lam = np.linalg.norm(new.positions - np.stack([c.center for c in cams])[new.camera], axis=1)
        true = fr.depths[new.camera, px[:, 1], px[:, 0]]
        err = np.abs(lam - true)[np.isfinite(true)] * 1000
        diff = np.linalg.norm(new.positions - old.positions, axis=1) * 1000
        print(
            f"{w}x{h}: {edges.n_rays} rays, {len(edges.seg_ray)} segments, {len(new)} CSPs; along-ray error vs "
            f"rendered depth median {np.median(err):.2f} mm, p90 {np.percentile(err, 90):.2f} mm; "
            f"distance to the reference's CSPs max {diff.max():.2g} mm"
        )


def voxels() -> None:
    """Voxel carving + surface voxels at matched accuracy on the analytic sphere (slow: a 192^3 carve)."""
    sc = A.sphere_scene()
    bounds = np.array([[-0.35] * 3, [0.35] * 3])
    for w, h in ((320, 240), (640, 480)):
        cams = A.ring_cameras(8, width=w, height=h)
        render = sc.render(cams)
        t = time.perf_counter()
        csp = extract_csps(cams, render.images, render.masks)
        t_csp = time.perf_counter() - t
        target = np.median(sc.distance(csp.positions))
        print(f"sphere {w}x{h}: {len(csp)} CSPs in {t_csp:.3f} s, median surface error {target * 1000:.3f} mm")
        for res in (64, 128, 192):
            t = time.perf_counter()
            vox = extract_voxel_surface_points(cams, render.images, render.masks, resolution=res, bounds=bounds)
            t_v = time.perf_counter() - t
            err = np.median(sc.distance(vox.positions))
            print(f"  voxels {res}^3: median error {err * 1000:.2f} mm in {t_v:.3f} s, {t_v / t_csp:.1f}x the CSPs")
            if err <= target:
                break


def profile() -> None:
    for w, h in ((320, 240), (640, 480)):
        cams, (fr,) = studio(w, h)
        extract_csps(cams, fr.images, fr.masks)
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(5):
            extract_csps(cams, fr.images, fr.masks)
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(8)
        print(f"\n=== {w}x{h}, 5 frames\n" + "\n".join(s.getvalue().splitlines()[:20]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--accuracy", action="store_true")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--voxels", action="store_true", help="also voxel carving at matched accuracy (minutes)")
    args = ap.parse_args()
    out = rows(args.quick)
    print(f"\n{'stage':16} {'size':32} {'time_s':>8} {'anchor_s':>9} {'ratio':>6}  anchor")
    for r in out:
        print(
            f"{r['stage']:16} {r['size']:32} {r['time_s']:8.4f} {r['anchor_time_s']:9.4f} {r['ratio']:6.1f}  "
            f"{r['anchor']}"
        )
    if args.accuracy:
        accuracy()
    if args.voxels:
        voxels()
    if args.profile:
        profile()


if __name__ == "__main__":
    main()
