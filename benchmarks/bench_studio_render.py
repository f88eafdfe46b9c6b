"""Seconds per 8-camera frame of the synthetic studio renderer.

    .venv/bin/python benchmarks/bench_studio_render.py [--frames 5] [--cameras 8] [--profile]

Reports the first frame (includes building the cached per-camera ray grids) and the mean over the
following frames of an exercise motion, at 320x240 and 640x480, with and without lens distortion.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from kinehull_plugins.studio.body import ArticulatedHuman
from kinehull_plugins.studio.motions import exercise
from kinehull_plugins.studio.render import _ray_grid_cached, render_frame
from kinehull_plugins.studio.rig import ring_rig


def bench(width: int, height: int, n_cameras: int, frames: int, distortion: float | None) -> tuple[float, float]:
    subject = ArticulatedHuman()
    cams = ring_rig(n_cameras, width, height, distortion=distortion)
    poses = exercise("left_shoulder", frames + 1, seed=0, subject=subject)
    _ray_grid_cached.cache_clear()
    t0 = time.perf_counter()
    render_frame(subject, poses[0], cams)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(1, frames + 1):
        render_frame(subject, poses[k], cams)
    return first, (time.perf_counter() - t0) / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--profile", action="store_true", help="cProfile one 640x480 frame")
    args = ap.parse_args()
    for distortion in (None, -0.2):
        for w, h in ((320, 240), (640, 480)):
            first, mean = bench(w, h, args.cameras, args.frames, distortion)
            label = "distorted" if distortion else "pinhole"
            print(f"{w}x{h} {label:9s} {args.cameras} cameras: first frame {first:.3f} s, then {mean:.3f} s/frame")
    if args.profile:
        subject = ArticulatedHuman()
        cams = ring_rig(args.cameras, 640, 480)
        render_frame(subject, subject.rest_pose(), cams)
        prof = cProfile.Profile()
        prof.enable()
        render_frame(subject, subject.rest_pose(), cams)
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(15)


if __name__ == "__main__":
    main()
