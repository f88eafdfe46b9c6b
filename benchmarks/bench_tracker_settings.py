"""Tracker accuracy under the issue's other settings: noisy captures and 640x480, both methods.

    .venv/bin/python benchmarks/bench_tracker_settings.py --quick
    .venv/bin/python benchmarks/bench_tracker_settings.py --clips cmu_01_01 --frames 20 --settings noisy-320 clean-640

The captures and the model are ``bench_tracker``'s (studio renderings of the CMU clips, 8 cameras,
the subject's true surface as the model, frame 0 from the true pose), so a row differs from that
benchmark's noise-free 320x240 row only by its setting. ``--models true RUN/artifacts/model.json``
tracks the same captures with a built body model as well (the chain body model -> tracker; the
true surface is ``true``): frame 0 then starts from the true pose in that model's hinge senses
(``accuracy.hinge_signs``), and ``--per-joint`` prints each row's per-joint table. The captures are
lit as ``--light`` says: ``lambert`` for the true surface (shaded as at rest), but a built model's
colours are its acquisition's, and ``body_model.toml`` renders that with ``none``, so ``auto``
(the default) picks ``none`` when a built model is among the models. Settings: ``clean-320``, ``noisy-320``,
``clean-640``, ``noisy-640`` (noisy: ``bench_tracker.NOISY``). Per clip, setting and method:
joint position error (mm; mean over frames and joints, the worst joint's mean, the largest single
error), angle RMSE (deg; ball joints as the geodesic angle, hinges as the hinge angle), the
median seconds per frame. Timing rows: hierarchical per frame at each setting, anchored to
all-at-once on the same capture (the two interleaved).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence

import numpy as np
from bench_tracker import CLIPS, METHODS, NOISY, accuracy_row, capture  # benchmarks/ is on the path (script or run_all)

from kinehull.artifacts import read_model
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.evaluation.mocap import accuracy_table
from kinehull_plugins.studio.capture import StudioCapture
from kinehull_plugins.studio.texture import Light
from kinehull_plugins.tracker.accuracy import hinge_signs, pose_accuracy
from kinehull_plugins.tracker.model import TrackModel, studio_model
from kinehull_plugins.tracker.track import TrackOptions, track

SETTINGS = {"clean-320": (320, False), "noisy-320": (320, True), "clean-640": (640, False), "noisy-640": (640, True)}


class RenderedFrames(Sequence):
    """``cap``'s frames as the tracker takes them, rendered when it reaches each (as
    ``bench_tracker.capture`` renders them all): at 640x480, 40 frames' float images, distance
    tables and pyramids held at once took 7-11 GB and were killed for memory on this machine."""

    def __init__(self, cap: StudioCapture):
        self.cap = cap

    def __len__(self) -> int:
        return len(self.cap)

    def __getitem__(self, k):  # type: ignore[override]
        return FrameImages(tuple(self.cap.cameras), *self.cap.render_frame(k)[:2], self.cap.frame_names[k])


def run(
    clips: list[str],
    frames: int,
    settings: list[str],
    methods: tuple[str, ...] = METHODS,
    models: Sequence[str] = ("true",),
    light: str = "auto",
    per_joint: bool = False,
) -> list[dict]:
    """One row per clip, setting, model and method (see the module doc). models: ``true`` (the
    subject's true surface) or paths of built models; light: ``lambert``, ``none`` or ``auto``."""
    by_name = {c.removesuffix(".bvh"): (c, start, sfps) for c, start, sfps in CLIPS}
    built = {m: TrackModel.of(read_model(m)) for m in models if m != "true"}
    lit = light == "lambert" or (light == "auto" and not built)
    table = []
    for name in clips:
        clip, start, sfps = by_name[name]
        for setting in settings:
            width, noisy = SETTINGS[setting]
            first, _ = capture(clip, start, sfps, 1, width, NOISY if noisy else None)
            spec = dataclasses.replace(first.spec, frames=frames, light=Light() if lit else None)
            cap = StudioCapture(spec)  # bench_tracker's capture
            views = RenderedFrames(cap)
            for label in models:
                model = built[label] if label in built else studio_model(cap.subject, 400, light=cap.spec.light)
                start_pose = cap.poses[0] * hinge_signs(model.tree, cap.subject.tree)
                for method in methods:
                    res = track(model, views, start_pose, TrackOptions(method=method))
                    extra = {"model": label} if len(models) > 1 or built else {}
                    table.append(
                        {
                            "clip": name,
                            "setting": setting,
                            **extra,
                            "method": method,
                            **accuracy_row(model, res.poses, cap),
                            "s/frame": float(np.median(res.seconds[1:])),
                        }
                    )
                    print(_line(table[-1]), flush=True)
                    if per_joint:
                        acc = pose_accuracy(model.tree, res.poses, cap.subject.tree, cap.poses)
                        print(accuracy_table(acc.joint_names, acc.position_mean_mm, acc.angle_rmse_deg), flush=True)
    return table


def timing_rows(table: list[dict]) -> list[dict]:
    """Hierarchical per frame against all-at-once, per clip and setting."""
    out = []
    for row in table:
        if row["method"] != "hierarchical":
            continue
        same = [
            r
            for r in table
            if (r["clip"], r["setting"], r.get("model")) == (row["clip"], row["setting"], row.get("model"))
        ]
        anchor = next((r for r in same if r["method"] == "all-at-once"), None)
        if anchor is None:
            continue
        width = SETTINGS[row["setting"]][0]
        out.append(
            {
                "stage": "tracker/hierarchical",
                "size": f"{row['clip']} {row['setting']}, 8x{width}x{width * 3 // 4}, per frame",
                "time_s": row["s/frame"],
                "anchor": "tracker/all-at-once",
                "anchor_time_s": anchor["s/frame"],
                "ratio": anchor["s/frame"] / row["s/frame"],
            }
        )
    return out


def rows(quick: bool) -> list[dict]:
    frames = 6 if quick else 20
    return timing_rows(run(["cmu_01_01"], frames, ["noisy-320", "clean-640"]))


def _fmt(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _line(row: dict) -> str:
    return "| " + " | ".join(_fmt(v) for v in row.values()) + " |"


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="6 frames of CMU 01_01, noisy-320 and clean-640")
    ap.add_argument("--clips", nargs="+", default=[c.removesuffix(".bvh") for c, _, _ in CLIPS])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--models", nargs="+", default=["true"], help="'true' (the true surface) or model.json paths")
    ap.add_argument("--light", default="auto", choices=["auto", "lambert", "none"])
    ap.add_argument("--per-joint", action="store_true", help="print each row's per-joint table")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.quick:
        args.clips, args.frames, args.settings = ["cmu_01_01"], 6, ["noisy-320", "clean-640"]
    table = run(args.clips, args.frames, args.settings, tuple(args.methods), args.models, args.light, args.per_joint)
    print("\n| " + " | ".join(table[0]) + " |")
    print("|" + "---|" * len(table[0]))
    for row in table:
        print(_line(row))
    print()
    for row in timing_rows(table):
        print(", ".join(f"{k}={_fmt(v)}" for k, v in row.items()))
    print(f"total {time.perf_counter() - t0:.0f} s")
