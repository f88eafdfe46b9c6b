"""The articulated tracker on studio captures of the CMU clips: accuracy, time per frame, visibility.

    .venv/bin/python benchmarks/bench_tracker.py            # 40 frames per clip at 320x240
    .venv/bin/python benchmarks/bench_tracker.py --quick    # 10 frames of the first two clips
    .venv/bin/python benchmarks/bench_tracker.py --quick --width 160
    .venv/bin/python benchmarks/bench_tracker.py --noisy    # NOISY: jittered silhouettes, pixel noise

Each clip is rendered by the studio (8 cameras, 30 fps, noise-free, Lambert light) from a second
into the clip (frame 0 of the CMU files is a synthetic T-pose); the model is the subject's true
surface (``tracker.model.studio_model``, 400 points a part, shaded as at the rest pose), so the
figures are the tracker's own error. Frame 0 starts from the true pose (the clips do not start in
the model's pose); every later frame from the constant-velocity prediction. Accuracy: joint
position error (mm, mean over frames, then over joints; "worst" the worst joint's mean, "max"
the largest single error), joint angle RMSE (deg; shoulders / hips the geodesic angle of the joint
rotation, elbows / knees the hinge angle). Visibility: of the (point, camera) pairs whose colour
term the visibility rule keeps at the true pose, the share the point is hidden from in that
camera (rendered depth nearer by 1 cm or more), and the share of truly visible pairs the rule
drops; for the facing rule alone and with the capsule occlusion test (the default).
``--noisy``: ``NOISY`` (silhouette boundaries jittered by 1 px, pixel noise of 3 grey levels, a
2% per-camera colour gain, calibration off by 0.1 deg and 2 mm). Timing rows (the runs
interleaved per clip): hierarchical per frame anchored to all-at-once, and the hierarchical fit
at its default (``skip_coarse_px=0.1``) anchored to every group coarse to fine; "prep s/frame"
is the frame's ``FrameImages`` (distance tables), not in "s/frame". Kernel rows, per call on
the first clip's frame 1: ``kernels.pose_rows`` (all points, 22 DOF) against
``FrameError.residuals`` + ``KinematicTree.chain_gradients`` (numpy), and the compiled colour
weights against ``facing_cameras`` + ``hidden_by_parts_reference`` + ``color_weights``, the
compiled normal equations (``PoseProblem.normal``: robust loss and ``JᵀJ`` in the loop) against
``pose_rows`` + ``lm.robustify`` + ``JᵀJ`` in numpy, and the compiled forward kinematics and
screws against ``KinematicTree.forward`` + ``chain_operands``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kinehull_plugins.aligner.error_model import FrameError, color_weights
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.lm import robustify
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec
from kinehull_plugins.studio.noise import NoiseParams
from kinehull_plugins.tracker.accuracy import pose_accuracy
from kinehull_plugins.tracker.kernels import motions_and_screws
from kinehull_plugins.tracker.model import TrackModel, studio_model
from kinehull_plugins.tracker.problem import FitOptions, PoseProblem
from kinehull_plugins.tracker.solve import SolveOptions
from kinehull_plugins.tracker.track import TrackOptions, track
from kinehull_plugins.tracker.visibility import facing_cameras, hidden_by_parts, hidden_by_parts_reference

MOCAP = "../shared/data/mocap"
#: clip file, first source frame, source fps override
CLIPS = (
    ("cmu_01_01.bvh", 120, None),
    ("cmu_131_01.bvh", 120, None),
    ("cmu_martial_acrnn_04.bvh", 240, None),
    ("cmu_salsa_acrnn_10.bvh", 120, 60.0),
)
COARSE = "hierarchical, skip_coarse_px=0"
#: label -> options: the two methods at their defaults (which skip the coarse level where the
#: prediction already fits), and the hierarchical fit taking every group coarse to fine
RUNS = {
    "hierarchical": TrackOptions(),
    "all-at-once": TrackOptions(method="all-at-once"),
    COARSE: TrackOptions(solve=SolveOptions(skip_coarse_px=0.0)),
}
METHODS = ("hierarchical", "all-at-once")
NOISY = NoiseParams(
    boundary_jitter_px=1.0, image_sigma=3.0, color_gain=0.02, calib_rotation_deg=0.1, calib_translation_m=0.002
)


def capture(clip: str, start: int, source_fps: float | None, frames: int, width: int, noise: NoiseParams | None = None):
    spec = StudioSpec(
        motion=f"bvh:{MOCAP}/{clip}", frames=frames, fps=30, start=start, source_fps=source_fps, width=width,
        height=width * 3 // 4, noise=noise or NoiseParams(),
    )  # fmt: skip
    cap = StudioCapture(spec)
    views = [FrameImages(tuple(cap.cameras), *cap.render_frame(k)[:2], cap.frame_names[k]) for k in range(len(cap))]
    return cap, views


def accuracy_row(model: TrackModel, poses: np.ndarray, cap: StudioCapture) -> dict:
    """The table's accuracy columns for ``poses`` (F, n_dof) tracked through ``cap``."""
    s = pose_accuracy(model.tree, poses, cap.subject.tree, cap.poses).scalars()
    return {
        "frames": len(cap),
        "joint mm mean": s["joint_position_mean_mm"],
        "worst joint mm": s["joint_position_worst_joint_mm"],
        "max mm": s["joint_position_max_mm"],
        "ball deg": s["ball_joint_angle_rmse_deg"],
        "hinge deg": s["hinge_angle_rmse_deg"],
    }


def prep_seconds(views: list[FrameImages]) -> float:
    """Median wall time (s) of building a frame's ``FrameImages`` from 8-bit images and masks."""
    out = []
    for v in views:
        images = v.images.astype(np.uint8)
        t0 = time.perf_counter()
        FrameImages(v.cameras, images, v.masks, v.label)
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def best_of(f, repeats: int = 5) -> float:
    """The least wall time (s) of ``repeats`` calls of f: the machine is shared, the minimum is the
    call's own cost."""
    out = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t0)
    return out


def kernel_rows(model: TrackModel, frame: FrameImages, pose: np.ndarray, size: str) -> list[dict]:
    """The compiled residual rows and colour weights against their numpy forms, per call."""
    tree, points, dofs = model.tree, np.arange(len(model)), np.arange(model.tree.n_dof)
    prob = PoseProblem(model, frame, pose, dofs, points, FitOptions())
    weights = np.zeros((len(model), len(frame.cameras)))
    weights.ravel()[prob.sel_index >= 0] = prob.sel_weight
    error = FrameError(frame, model.rgb, weights)
    T = tree.forward(pose)
    X = model.world(pose)

    def numpy_rows():  # the evaluation as PoseProblem did it before pose_rows
        Tn = tree.forward(pose)
        Xn = np.einsum("nij,nj->ni", Tn[model.part, :3, :3], model.local) + Tn[model.part, :3, 3]
        res = error.residuals(Xn)
        return tree.chain_gradients(pose, model.part[res.point], Xn[res.point], res.grad, dofs, Tn)

    def numpy_weights():
        vis = facing_cameras(X, model.world_normals(pose), frame.centres)
        pt, cam = np.nonzero(vis)
        ends, radii = model.world_capsules(T), model.capsules[1]
        hidden = hidden_by_parts_reference(X[pt], model.part[pt], frame.centres[cam], ends, radii)
        vis[pt[hidden], cam[hidden]] = False
        return color_weights(X, vis, frame)

    def robust_rows():  # the LM's input before pose_normal: rows, robust loss and JᵀJ in numpy
        r, J = robustify(*prob.evaluate(prob.x0), "cauchy", 5.0)
        return r @ r, J.T @ J, J.T @ r

    def numpy_kinematics():
        Tn = tree.forward(pose)
        return tree.chain_operands(pose, dofs, Tn)

    fast_rows = best_of(lambda: prob.evaluate(prob.x0))
    fast_weights = best_of(lambda: PoseProblem(model, frame, pose, dofs, points, FitOptions()))
    fast_normal = best_of(lambda: prob.normal(prob.x0))
    fast_kinematics = best_of(lambda: motions_and_screws(pose, dofs, *model.tree_arrays), 50)
    row = {"size": f"{len(model)} points, 22 DOF, {size}, per call", "anchor_time_s": 0.0}
    out = [
        {**row, "stage": "tracker/pose_rows", "anchor": "FrameError + chain_gradients (numpy)"},
        {**row, "stage": "tracker/colour weights (PoseProblem)", "anchor": "facing + capsules + color_weights (numpy)"},
        {**row, "stage": "tracker/normal equations (pose_normal)", "anchor": "pose_rows + robustify + JᵀJ"},
        {**row, "stage": "tracker/motions_and_screws", "anchor": "forward + chain_operands (numpy, scipy)"},
    ]
    fasts = (fast_rows, fast_weights, fast_normal, fast_kinematics)
    slows = (best_of(numpy_rows), best_of(numpy_weights), best_of(robust_rows), best_of(numpy_kinematics, 50))
    for r, fast, slow in zip(out, fasts, slows):
        r.update(time_s=fast, anchor_time_s=slow, ratio=slow / fast)
    return [{k: r[k] for k in ("stage", "size", "time_s", "anchor", "anchor_time_s", "ratio")} for r in out]


def visibility_shares(cap: StudioCapture, model: TrackModel, k: int, occlusion: bool) -> tuple[float, float]:
    """(hidden share of the kept pairs, share of the truly visible pairs dropped) at frame k's true
    pose, for the facing rule alone or with the capsule occlusion test."""
    pose = cap.poses[k]
    render = cap.render_clean(k)
    T = model.tree.forward(pose)
    X, n = model.world(pose), model.world_normals(pose)
    centres = np.stack([c.center for c in cap.true_cameras])
    kept = facing_cameras(X, n, centres)
    if occlusion:
        pt, cam = np.nonzero(kept)
        hidden = hidden_by_parts(X[pt], model.part[pt], centres[cam], model.world_capsules(T), model.capsules[1])
        kept[pt[hidden], cam[hidden]] = False
    visible = np.zeros_like(kept)
    for c, cam in enumerate(cap.true_cameras):
        xc = X @ cam.R.T + cam.T
        uv = cam.project(X)
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        ok = (xc[:, 2] > 0) & (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
        depth = np.full(len(X), np.inf)
        depth[ok] = render.depths[c][v[ok], u[ok]]
        visible[:, c] = ok & (np.linalg.norm(xc, axis=1) <= depth + 0.01)  # depth: distance along the ray
    fr = FrameImages(tuple(cap.true_cameras), render.images, render.masks)
    w = color_weights(X, kept, fr) > 0  # the pairs whose colour term counts
    return float((w & ~visible).sum() / max(1, w.sum())), float((visible & ~kept).sum() / max(1, visible.sum()))


def run(quick: bool, width: int, noise: NoiseParams | None = None) -> tuple[list[dict], list[dict]]:
    frames = 10 if quick else 40
    table, timing = [], []
    size = f"8x{width}x{width * 3 // 4}"
    for c, (clip, start, sfps) in enumerate(CLIPS[:2] if quick else CLIPS):
        cap, views = capture(clip, start, sfps, frames, width, noise)
        prep = prep_seconds(views)
        model = studio_model(cap.subject, 400, light=cap.spec.light)
        if c == 0:
            timing += kernel_rows(model, views[1], cap.poses[1], size)
        shares = {occ: [visibility_shares(cap, model, k, occ) for k in range(0, len(cap), 5)] for occ in (False, True)}
        seconds = {}
        for label, options in RUNS.items():
            res = track(model, views, cap.poses[0], options)
            seconds[label] = float(np.median(res.seconds[1:]))
            table.append(
                {
                    "clip": clip.removesuffix(".bvh"),
                    "method": label,
                    **accuracy_row(model, res.poses, cap),
                    "s/frame": seconds[label],
                    "frames/s": 1 / seconds[label],
                    "evals/frame": float(res.n_evals[1:].mean()),
                    "prep s/frame": prep,
                    "hidden kept % (facing)": 100 * float(np.mean([h for h, _ in shares[False]])),
                    "visible dropped % (facing)": 100 * float(np.mean([d for _, d in shares[False]])),
                    "hidden kept %": 100 * float(np.mean([h for h, _ in shares[True]])),
                    "visible dropped %": 100 * float(np.mean([d for _, d in shares[True]])),
                }
            )
        for stage, anchor in (("hierarchical", "all-at-once"), ("hierarchical", COARSE)):
            timing.append(
                {
                    "stage": f"tracker/{stage}",
                    "size": f"{clip.removesuffix('.bvh')}, {size}, per frame",
                    "time_s": seconds[stage],
                    "anchor": f"tracker/{anchor}",
                    "anchor_time_s": seconds[anchor],
                    "ratio": seconds[anchor] / seconds[stage],
                }
            )
    return table, timing


def rows(quick: bool) -> list[dict]:
    return run(quick, 320)[1]


def _fmt(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--noisy", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    table, timing = run(args.quick, args.width, NOISY if args.noisy else None)
    keys = list(table[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in table:
        print("| " + " | ".join(_fmt(row[k]) for k in keys) + " |")
    print()
    for row in timing:
        print(", ".join(f"{k}={_fmt(v)}" for k, v in row.items()))
    print(f"total {time.perf_counter() - t0:.0f} s")
