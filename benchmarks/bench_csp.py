"""CSP extraction speed and accuracy per 8-camera frame (plain script, not pytest).

For each image size: the exact extractor (bounding edges + CSPs) on a studio frame (the synthetic
textured human), the per-ray reference on a random subset of rays (time extrapolated to all rays),
and voxel carving + surface voxels at matched accuracy: on the analytic sphere
(kinehull_plugins.studio.analytic), grids of 64, 128, 192 voxels a side until the surface voxels'
median distance to the true surface is at most the CSPs' (it never is: voxel centres stay ~1-2 mm
off while CSPs are at ~0.05 mm, so the finest grid is reported as the closest match). Ratios are
against the exact extractor measured in the same run.

Usage: .venv/bin/python benchmarks/bench_csp.py [--sizes 320x240 640x480] [--ref-rays 150] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import numpy as np

from kinehull_plugins.csp import bounding_edges, bounding_edges_reference, csps_from_edges, extract_voxel_surface_points
from kinehull_plugins.hull.carving import Grid, carve
from kinehull_plugins.studio import analytic as A
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec


def studio_frame(width: int, height: int):
    """(cameras, images, masks, depths, label)."""
    cap = StudioCapture(StudioSpec(width=width, height=height, n_cameras=8, frames=2))
    fr = cap.render_clean(0)
    return cap.true_cameras, fr.images, fr.masks, fr.depths, "studio human, clean render, frame 0"


def timed(fn, *a, **k):
    t = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", default=["320x240", "640x480"])
    ap.add_argument("--step", type=int, default=2)
    ap.add_argument("--ref-rays", type=int, default=150)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    for size in args.sizes:
        w, h = (int(x) for x in size.split("x"))
        cams, imgs, masks, depths, label = studio_frame(w, h)
        print(f"\n=== {size}, 8 cameras: {label}")
        edges, t_edges = timed(bounding_edges, cams, masks, step=args.step)
        csp, t_csp = timed(csps_from_edges, cams, imgs, masks, edges)
        t_exact = t_edges + t_csp
        print(
            f"exact: {edges.n_rays} rays, {len(edges.seg_ray)} segments, {len(csp)} CSPs: "
            f"edges {t_edges:.3f} s + CSPs {t_csp:.3f} s = {t_exact:.3f} s"
        )
        if depths is not None:
            # Along-ray error: a CSP lies on its source pixel's ray; the render's depth there is the truth.
            px = edges.samples.inner[np.unique(edges.seg_ray)]
            lam = np.linalg.norm(csp.positions - np.stack([c.center for c in cams])[csp.camera], axis=1)
            true = depths[csp.camera, px[:, 1], px[:, 0]]
            err = np.abs(lam - true)[np.isfinite(true)] * 1000
            print(
                f"  CSP along-ray error vs rendered depth: median {np.median(err):.2f} mm, "
                f"p90 {np.percentile(err, 90):.2f} mm"
            )
        # Reference on a subset, extrapolated.
        rng = np.random.default_rng(0)
        sub = np.sort(rng.choice(edges.n_rays, min(args.ref_rays, edges.n_rays), replace=False))
        ends = edges.endpoints().reshape(-1, 3)
        dist = np.linalg.norm(ends[:, None] - np.stack([c.center for c in cams])[None], axis=2)
        lam_range = (max(0.0, dist.min() - 0.2), dist.max() + 0.2)
        foot = np.median(dist) / cams[0].K[0, 0]
        lam_step = foot / 4
        _, t_ref = timed(
            bounding_edges_reference, cams, masks, edges.samples, sub, lam_step=lam_step, lam_range=lam_range
        )
        t_ref_all = t_ref * edges.n_rays / len(sub)
        print(
            f"reference: {len(sub)} rays in {t_ref:.3f} s (lambda step {lam_step * 1000:.2f} mm = 1/4 px, "
            f"over {lam_range[0]:.2f}-{lam_range[1]:.2f} m)"
            f" -> {t_ref_all:.2f} s for all rays, edges only: {t_ref_all / t_edges:.1f}x the exact edges"
        )
        # Voxel carving at matched accuracy on the analytic sphere at this size.
        scam = A.ring_cameras(8, width=w, height=h)
        sc = A.sphere_scene()
        srender = sc.render(scam)
        simgs, smasks = srender.images, srender.masks
        se = bounding_edges(scam, smasks, step=args.step)
        (sc_csp, t_s) = timed(csps_from_edges, scam, simgs, smasks, se)
        t_s += timed(bounding_edges, scam, smasks, step=args.step)[1]
        target = np.median(sc.distance(sc_csp.positions))
        print(f"sphere: exact CSPs {len(sc_csp)} in {t_s:.3f} s, median surface error {target * 1000:.3f} mm")
        bounds = np.array([[-0.35] * 3, [0.35] * 3])
        for res in (64, 128, 192):
            vox, t_v = timed(extract_voxel_surface_points, scam, simgs, smasks, resolution=res, bounds=bounds)
            err = np.median(sc.distance(vox.positions))
            g = Grid.from_bounds(bounds, res)
            _, t_c = timed(carve, scam, smasks, g)
            print(
                f"  voxels {res}^3 ({g.voxel_size * 1000:.1f} mm): carve {t_c:.3f} s, carve + surface points "
                f"{t_v:.3f} s, median error {err * 1000:.2f} mm, {t_v / t_s:.1f}x the exact CSPs"
            )
            if err <= target:
                break
        else:
            print(f"  no grid up to 192^3 matched the CSPs' {target * 1000:.3f} mm (last: {err * 1000:.2f} mm)")
        if args.profile:
            pr = cProfile.Profile()
            pr.enable()
            csps_from_edges(cams, imgs, masks, bounding_edges(cams, masks, step=args.step))
            pr.disable()
            s = io.StringIO()
            pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(10)
            print("\n".join(s.getvalue().splitlines()[:28]))


if __name__ == "__main__":
    main()
