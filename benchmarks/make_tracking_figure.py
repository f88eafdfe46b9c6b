"""Render docs/images/tracking_joint_angles.png: the paper's Fig. 8 for one tracked studio clip.

Usage: .venv/bin/python benchmarks/make_tracking_figure.py [--clip cmu_01_01] [--frames 40]
    [--width 320] [--out docs/images/tracking_joint_angles.png]

The clip is ``bench_tracker``'s capture (8 cameras, noise-free), tracked hierarchically from its
true first pose with the subject's true surface as the model; the plot is ``evaluator/mocap``'s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench_tracker import CLIPS, capture  # benchmarks/ is on the path when run as a script

from kinehull_plugins.evaluation.angle_plots import joint_angles, plot_joint_angles, recovered_joints
from kinehull_plugins.tracker.accuracy import pose_accuracy
from kinehull_plugins.tracker.model import studio_model
from kinehull_plugins.tracker.track import TrackOptions, track

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", default="cmu_01_01")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs/images/tracking_joint_angles.png"
    )
    args = ap.parse_args()
    clip, start, sfps = next(c for c in CLIPS if c[0].removesuffix(".bvh") == args.clip)
    cap, views = capture(clip, start, sfps, args.frames, args.width)
    model = studio_model(cap.subject, 400, light=cap.spec.light)
    res = track(model, views, cap.poses[0], TrackOptions())
    acc = pose_accuracy(model.tree, res.poses, cap.subject.tree, cap.poses)
    est, true = joint_angles(model.tree, res.poses), joint_angles(cap.subject.tree, cap.poses)
    plot_joint_angles(est, true, args.out, acc.angle_rmse_deg, 30.0, recovered_joints(model.tree, res.recoveries))
    print(f"{args.out}: {acc.scalars()}; recoveries {res.recoveries}")
