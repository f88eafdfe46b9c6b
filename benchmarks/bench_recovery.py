"""Lost-limb recovery on the martial-arts kick (CMU martial_acrnn_04 from its 8th second): the
right knee moves up to 26 cm a frame, and without recovery the right leg is lost from frame 39 on.

    .venv/bin/python benchmarks/bench_recovery.py            # 48 frames at 320x240
    .venv/bin/python benchmarks/bench_recovery.py --quick    # only frames 34..47 tracked

8 cameras, noise-free, the subject's true surface as the model (``bench_tracker``'s setup), frame 0
from the true pose, hierarchical; the same clip tracked with recovery off (the anchor) and on.
Figures: joint position error (mm, mean and max), ball / hinge angle RMSE (deg), frames with a
limb more than 10 cm off (joint centres and tips, ``accuracy.limb_offsets_m``), the longest run
of such frames, the recoveries, and the time per frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from bench_tracker import capture

from kinehull_plugins.tracker.accuracy import limb_offsets_m, pose_accuracy
from kinehull_plugins.tracker.model import studio_model
from kinehull_plugins.tracker.track import TrackOptions, track

CLIP, START = "cmu_martial_acrnn_04.bvh", 240
LOST_M = 0.10


def longest_run(flags: np.ndarray) -> int:
    """The longest run of True in flags (F,)."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def measure(quick: bool) -> list[dict]:
    frames, width = 48, 320
    cap, views = capture(CLIP, START, None, frames, width)
    first = 34 if quick else 0  # quick: from the true pose a few frames before the leg is lost
    views, truth, names = views[first:], cap.poses[first:], cap.frame_names[first:]
    model = studio_model(cap.subject, 400, light=cap.spec.light)
    out = []
    for enabled in (False, True):
        options = TrackOptions(recovery=dataclasses.replace(TrackOptions().recovery, enabled=enabled))
        t0 = time.perf_counter()
        res = track(model, views, truth[0], options)
        seconds = time.perf_counter() - t0
        s = pose_accuracy(model.tree, res.poses, cap.subject.tree, truth).scalars()
        _, off = limb_offsets_m(model.tree, res.poses, cap.subject.tree, truth, model.tips())
        lost = (off > LOST_M).any(axis=1)
        out.append(
            {
                "recovery": enabled,
                "size": f"{len(views)}f {width}x{width * 3 // 4}",
                "joint mm mean": s["joint_position_mean_mm"],
                "joint mm max": s["joint_position_max_mm"],
                "ball deg": s["ball_joint_angle_rmse_deg"],
                "hinge deg": s["hinge_angle_rmse_deg"],
                "limb off max cm": 100 * float(off.max()),
                "frames >10cm": int(lost.sum()),
                "longest lost run": longest_run(lost),
                "recoveries": " ".join(f"{names[k]}:{name}" for k, name in res.recoveries) or "-",
                "attempts": len(res.attempts),
                "s/frame": seconds / len(views),
                "time_s": seconds,
            }
        )
    return out


def rows(quick: bool) -> list[dict]:
    """The benchmark rows: tracking with recovery, anchored to the same clip without it."""
    off, on = measure(quick)
    return [
        {
            "stage": "tracker recovery (kick)",
            "size": on["size"],
            "time_s": on["time_s"],
            "anchor": "recovery off",
            "anchor_time_s": off["time_s"],
            "ratio": off["time_s"] / on["time_s"],
        }
    ]


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    table = measure(args.quick)
    keys = list(table[0])
    print(" | ".join(keys))
    for r in table:
        print(" | ".join(f"{r[k]:.2f}" if isinstance(r[k], float) else str(r[k]) for k in keys))
