"""Lost-limb recovery: clips tracked with recovery off (the anchor) and on.

    .venv/bin/python benchmarks/bench_recovery.py                    # the kick, 48 frames at 320x240
    .venv/bin/python benchmarks/bench_recovery.py --quick            # the kick, frames 34..47 only
    .venv/bin/python benchmarks/bench_recovery.py --clip tpose       # CMU 01_01 from its T-pose, 20 frames
    .venv/bin/python benchmarks/bench_recovery.py --clip cmu_131_01  # a calm clip: false alarms cost time
    .venv/bin/python benchmarks/bench_recovery.py --clip kick40 --noisy --model RUN/artifacts/model.json

Clips (``CLIPS``): ``kick``, CMU martial_acrnn_04 from its 8th second, 48 frames (the right knee
moves up to 26 cm a frame; without recovery the right leg is lost from frame 38 on); ``kick40``,
its first 40 frames (``bench_tracker``'s); ``tpose``, CMU 01_01 from source frame 0, the BVH's
reference T-pose, 20 frames (both arms jump 40-80 cm between frames 0 and 1); ``cmu_131_01``,
40 frames from source frame 120 (no limb is lost: every attempt is a false alarm). 8 cameras,
320x240, ``bench_tracker``'s studio captures (``--noisy``: ``bench_tracker.NOISY``); the model is
the subject's true surface (400 points a part), or ``--model`` a built one (then the clip is lit
as its acquisition, ``none``, and frame 0 starts from the true pose in the model's hinge senses);
frame 0 from the true pose, hierarchical. Figures: joint position error (mm, mean and max), ball /
hinge angle RMSE (deg), frames with a limb more than 10 cm off (joint centres and tips,
``accuracy.limb_offsets_m``), the longest run of such frames, the recoveries, the attempts
(suspects tried, re-acquired or not), and the **CPU** seconds per frame of ``track``
(``time.process_time``; the frames prepared beforehand, each run's own), after a 2-frame warm-up
that loads the numba caches. Run it with ``NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from bench_tracker import NOISY, capture

from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.studio.capture import StudioCapture
from kinehull_plugins.tracker.accuracy import hinge_signs, limb_offsets_m, pose_accuracy
from kinehull_plugins.tracker.model import TrackModel, studio_model
from kinehull_plugins.tracker.track import TrackOptions, track

#: name -> (BVH file, first source frame, frames)
CLIPS = {
    "kick": ("cmu_martial_acrnn_04.bvh", 240, 48),
    "kick40": ("cmu_martial_acrnn_04.bvh", 240, 40),
    "tpose": ("cmu_01_01.bvh", 0, 20),
    "cmu_131_01": ("cmu_131_01.bvh", 120, 40),
}
LOST_M = 0.10


def longest_run(flags: np.ndarray) -> int:
    """The longest run of True in flags (F,)."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def measure(quick: bool, clip: str = "kick", noisy: bool = False, model_path: str | None = None) -> list[dict]:
    """One row with recovery off, one with it on (see the module doc)."""
    bvh, start, frames = CLIPS[clip]
    width = 320
    cap, _ = capture(bvh, start, None, 1, width, NOISY if noisy else None)
    spec = dataclasses.replace(cap.spec, frames=frames, light=None if model_path else cap.spec.light)
    cap = StudioCapture(spec)
    rendered = [cap.render_frame(k)[:2] for k in range(len(cap))]
    first = 34 if quick and clip == "kick" else 0  # quick: from the true pose a few frames before the leg is lost
    truth, names = cap.poses[first:], cap.frame_names[first:]
    if model_path:
        from kinehull.artifacts import read_model

        model = TrackModel.of(read_model(model_path))
        signs = hinge_signs(model.tree, cap.subject.tree)
    else:
        model, signs = studio_model(cap.subject, 400, light=cap.spec.light), np.ones(cap.subject.tree.n_dof)

    def views() -> list[FrameImages]:  # each run its own: a frame keeps the pyramid levels it built
        return [FrameImages(tuple(cap.cameras), *rendered[k], cap.frame_names[k]) for k in range(first, len(cap))]

    track(model, views()[:2], truth[0] * signs)  # numba caches
    out = []
    for enabled in (False, True):
        options = TrackOptions(recovery=dataclasses.replace(TrackOptions().recovery, enabled=enabled))
        frames_k = views()
        t0 = time.process_time()
        res = track(model, frames_k, truth[0] * signs, options)
        seconds = time.process_time() - t0
        s = pose_accuracy(model.tree, res.poses, cap.subject.tree, truth).scalars()
        _, off = limb_offsets_m(model.tree, res.poses, cap.subject.tree, truth, model.tips())
        lost = (off > LOST_M).any(axis=1)
        out.append(
            {
                "recovery": enabled,
                "size": f"{clip}{' noisy' if noisy else ''} {len(frames_k)}f {width}x{width * 3 // 4}",
                "joint mm mean": s["joint_position_mean_mm"],
                "joint mm max": s["joint_position_max_mm"],
                "ball deg": s["ball_joint_angle_rmse_deg"],
                "hinge deg": s["hinge_angle_rmse_deg"],
                "limb off max cm": 100 * float(off.max()),
                "frames >10cm": int(lost.sum()),
                "longest lost run": longest_run(lost),
                "recoveries": " ".join(f"{names[k]}:{name}" for k, name in res.recoveries) or "-",
                "attempts": len(res.attempts),
                "cpu s/frame": seconds / len(frames_k),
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
    ap.add_argument("--quick", action="store_true", help="the kick: frames 34..47 only")
    ap.add_argument("--clip", default="kick", choices=list(CLIPS))
    ap.add_argument("--noisy", action="store_true", help="bench_tracker.NOISY")
    ap.add_argument("--model", default=None, help="a built model's model.json (default: the true surface)")
    args = ap.parse_args()
    table = measure(args.quick, args.clip, args.noisy, args.model)
    keys = list(table[0])
    print(" | ".join(keys))
    for r in table:
        print(" | ".join(f"{r[k]:.3f}" if isinstance(r[k], float) else str(r[k]) for k in keys))
