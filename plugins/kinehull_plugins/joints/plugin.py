"""Joint stages: the articulation point of two parts from their recovered rigid motions (§3.3)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import Joint, Joints, RigidMotions, Segmentation, SurfacePoints
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.joints.anchor import ANCHOR_PARTS, csp_anchor, labelled_points, part_labels
from kinehull_plugins.joints.solve import (
    DEFAULT_MIN_ROTATION_DEG,
    DEFAULT_RANK_TOL,
    JointFit,
    JointSolveError,
    anchored,
    joint_fit,
    point_mismatch_mm,
    robust_joint_fit,
)

#: A frame is reported as an outlier at this weight or less: its Cauchy mismatch (position or swing)
#: three scales or more off. Half weight (one scale) named 5-6 of 20 frames of every noise-free elbow
#: and knee (the swing scale's 2 degree floor; their lowest weights 0.21-0.35, docs/joints.md),
#: while the frames truly off on the noisy elbows weigh 0.00-0.02.
OUTLIER_WEIGHT = 0.1


class JointParams(Params):
    parent: int = Field(0, ge=0, description="part index (row of the motions) of the parent part")
    child: int = Field(1, ge=0, description="part index of the child part")
    joint: str = Field("joint", min_length=1, description="the joint's name")
    rank_tol: float = Field(DEFAULT_RANK_TOL, gt=0, lt=1, description="s3/s1 below this is a hinge (rank 2)")
    min_frames: int = Field(3, ge=2, description="fewer frames is an error")
    min_rotation_deg: float = Field(
        DEFAULT_MIN_ROTATION_DEG, ge=0, description="largest relative rotation below this is an error (no motion)"
    )
    anchor: tuple[float, float, float] | None = Field(
        None, description="point (m, reference frame) whose nearest point on a hinge axis is the centre"
    )
    anchor_from: Literal["midpoint", "parent", "child"] = Field(
        "child", description="with points and no anchor: whose CSP centroid gives the anchor (both: midpoint)"
    )
    anchor_tol_m: float = Field(0.02, gt=0, description="a CSP moves with a part if it stays this near the surface")
    max_mismatch_mm: float = Field(
        60.0, gt=0, description="warn when no point moves with both parts better than this (RMS, mm)"
    )


class RobustJointParams(JointParams):
    scale_mm: float = Field(2.0, gt=0, description="least Cauchy scale of the per-frame Eq. 8 mismatch")
    swing_scale_deg: float = Field(
        2.0, ge=0, description="least Cauchy scale of each frame's swing off the shared axis (0: position weights only)"
    )
    trials: int = Field(200, ge=1, description="random frame triples for the least-median seed")
    iterations: int = Field(20, ge=1, description="reweighting iterations at most")


def check_parts(joint: str, parent: int, child: int, motions: RigidMotions) -> tuple[str, str]:
    """The (parent, child) part names; StageError naming the joint unless they are two distinct parts."""
    P = len(motions.part_names)
    if P < 2:
        raise StageError(f"joint {joint!r}: the motions hold {P} part(s); a joint needs two")
    if max(parent, child) >= P or parent == child:
        raise StageError(
            f"joint {joint!r}: parent {parent} and child {child} must be two distinct parts of 0..{P - 1} "
            f"({', '.join(motions.part_names)})"
        )
    return motions.part_names[parent], motions.part_names[child]


class SvdJoint(Stage):
    """Articulation point (and hinge axis) of two parts: Eq. 9 over all frames by SVD least squares."""

    kind = "joints"
    name = "svd"
    Params = JointParams
    inputs = {
        "motions": Port(RigidMotions, "rigid motions of at least the two parts"),
        "points": Port(SurfacePoints, "CSPs: where along a hinge's axis the joint is", optional=True),
        "segmentation": Port(
            Segmentation, "the parts' labels of the points: every frame's CSPs give the anchor", optional=True
        ),
    }
    outputs = {"joints": Port(Joints, "the joint between the parent and the child part")}

    def fit(self, M_A: np.ndarray, M_B: np.ndarray, anchor: np.ndarray | None, ctx: Context) -> JointFit:
        """The joint of two parts' (F, 4, 4) motions, its hinge point nearest ``anchor`` (3,) if given."""
        p: JointParams = self.params  # type: ignore[assignment]
        return joint_fit(
            M_A, M_B, rank_tol=p.rank_tol, anchor=anchor, min_frames=p.min_frames, min_rotation_deg=p.min_rotation_deg
        )

    def run(
        self,
        ctx: Context,
        motions: RigidMotions,
        points: SurfacePoints | None = None,
        segmentation: Segmentation | None = None,
    ) -> dict:
        p: JointParams = self.params  # type: ignore[assignment]
        names = check_parts(p.joint, p.parent, p.child, motions)
        anchor = None if p.anchor is None else np.array(p.anchor)
        try:
            fit = self.fit(motions.poses[p.parent], motions.poses[p.child], anchor, ctx)
        except JointSolveError as exc:
            raise StageError(f"joint {p.joint!r} between parts {names[0]!r} and {names[1]!r}: {exc}") from None
        mismatch = point_mismatch_mm(motions.poses[p.parent], motions.poses[p.child])
        rms = float(np.sqrt(np.mean(mismatch**2)))
        if rms > p.max_mismatch_mm:
            worst = ", ".join(motions.frame_names[t] for t in np.argsort(mismatch)[::-1][:5])
            ctx.warn(
                f"joint {p.joint!r}: no point moves with both parts {names[0]!r} and {names[1]!r} (Eq. 8 mismatch "
                f"{rms:.0f} mm RMS at best, > {p.max_mismatch_mm:g} mm; worst frames {worst}): is more than one "
                "joint moving (a part that is not rigid)?"
            )
        if fit.anchor == "min-norm" and points is not None:
            fit = self._csp_anchored(ctx, fit, motions, points, segmentation)
        joint = Joint(
            p.joint,
            p.parent,
            p.child,
            fit.centre,
            fit.axis,
            fit.residual_mm,
            fit.rank,
            fit.singular_values,
            fit.anchor,
            *names,
        )
        return {"joints": Joints((joint,))}

    def _csp_anchored(
        self,
        ctx: Context,
        fit: JointFit,
        motions: RigidMotions,
        points: SurfacePoints,
        segmentation: Segmentation | None,
    ) -> JointFit:
        p: JointParams = self.params  # type: ignore[assignment]
        if len(points) != len(motions.frame_names):
            raise StageError(
                f"joint {p.joint!r}: {len(points)} frames of points for {len(motions.frame_names)} of motions"
            )
        ref = motions.reference_frame
        frames = [f["positions"] for f in points.frames]
        if segmentation is not None:
            try:
                segmentation.check_points(points)
            except ValueError as exc:
                raise StageError(f"joint {p.joint!r}: the segmentation: {exc}") from None
            rows = (p.parent, p.child)
            wanted = [rows[i] for i in ANCHOR_PARTS[p.anchor_from]]
            parts = [labelled_points(frames, segmentation.labels, motions.poses, q) for q in wanted]
            if all(len(X) for X in parts):
                centre = np.mean([X.mean(axis=0) for X in parts], axis=0)
                return anchored(fit, centre, "csp-centroids")
            ctx.warn(f"joint {p.joint!r}: the segmentation labels no CSP of the {p.anchor_from} part(s)")
        pair = motions.poses[[p.parent, p.child]]
        labels = part_labels(frames[ref], frames, pair, ref, p.anchor_tol_m)
        anchor = csp_anchor(frames[ref], labels, p.anchor_from)
        if anchor is None:
            ctx.warn(
                f"joint {p.joint!r}: no reference CSPs move with the {p.anchor_from} part(s) within "
                f"{p.anchor_tol_m} m: the hinge point is the min-norm one"
            )
            return fit
        return anchored(fit, anchor, "csp-centroids")


class RobustSvdJoint(SvdJoint):
    """Like joints/svd, but frames whose motions are wrong barely count (least-median seed, Cauchy IRLS)."""

    name = "robust-svd"
    Params = RobustJointParams

    def fit(self, M_A: np.ndarray, M_B: np.ndarray, anchor: np.ndarray | None, ctx: Context) -> JointFit:
        p: RobustJointParams = self.params  # type: ignore[assignment]
        fit = robust_joint_fit(
            M_A,
            M_B,
            rank_tol=p.rank_tol,
            anchor=anchor,
            min_frames=p.min_frames,
            min_rotation_deg=p.min_rotation_deg,
            scale_mm=p.scale_mm,
            swing_scale_deg=p.swing_scale_deg,
            trials=p.trials,
            iterations=p.iterations,
            seed=int(ctx.rng().integers(2**31)),
        )
        out = np.flatnonzero(fit.weights <= OUTLIER_WEIGHT)
        if len(out):
            ctx.warn(
                f"joint {p.joint!r}: {len(out)} frame(s) counted at a tenth of the weight or less as outliers "
                f"(position, or swing off the hinge): {', '.join(map(str, out[:10]))}"
            )
        return fit
