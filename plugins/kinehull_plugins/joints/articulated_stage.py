"""The ``joints/articulated-lm`` stage: a joint refined against the images with the articulation as a
constraint (``articulated.py``), from another joint stage's estimate."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from kinehull.artifacts import Joint, Joints, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.geometry.rigid import to_reference
from kinehull.stage import Context, Params, Port, Slot, Stage, StageError
from kinehull_plugins.aligner.csp_set import MIN_CSPS, CSPSet
from kinehull_plugins.aligner.error_model import DEFAULT_ALPHA, DEFAULT_TAU, ErrorOptions
from kinehull_plugins.aligner.frame_store import frame_images
from kinehull_plugins.aligner.lm import LMSettings
from kinehull_plugins.joints.anchor import centre_on_axis, labelled_points
from kinehull_plugins.joints.articulated import (
    Articulation,
    FrameData,
    Refined,
    RefineOptions,
    refine_articulation,
    twist_angles,
)
from kinehull_plugins.joints.plugin import check_parts
from kinehull_plugins.joints.solve import eq9_system, frame_residuals_mm
from kinehull_plugins.joints.solve import joint_fit as svd_fit


class ArticulatedParams(Params):
    # joint.toml's robust solve: EM's motions leave a hinge's s3/s1 near 0.09 (docs/joints.md).
    start: Slot = Field(
        Slot(plugin="robust-svd", rank_tol=0.15),
        description="the joint stage whose estimate (hinge or ball, centre, axis) the refinement starts from",
    )
    parent: int = Field(0, ge=0, description="part index (row of the motions) of the parent part, held fixed")
    child: int = Field(1, ge=0, description="part index of the child part, moved about the joint")
    joint: str = Field("joint", min_length=1, description="the joint's name")
    alpha: float = Field(DEFAULT_ALPHA, gt=0, description="weight of squared silhouette pixels vs colour units")
    tau: float = Field(DEFAULT_TAU, gt=0, description="pixels over which the colour term fades at contours")
    loss: Literal["linear", "huber", "soft_l1", "cauchy", "arctan"] = Field("cauchy", description="robust loss")
    f_scale: float = Field(5.0, gt=0, description="robust loss scale, colour units")
    levels: int = Field(2, ge=1, le=5, description="image pyramid levels, coarse to fine")
    coarse_points: int = Field(500, ge=0, description="child CSPs per frame at the coarse levels (0: all)")
    max_points: int = Field(1500, ge=0, description="child CSPs per frame at the finest level (0: all)")
    reweights: int = Field(3, ge=1, description="solves per level, each holding its start's colour weights")
    max_iters: int = Field(30, ge=1, description="Levenberg-Marquardt iterations per solve")
    min_points: int = Field(
        MIN_CSPS, ge=3, description="fewer child CSPs in the reference frame: the start's joint is kept (a warning)"
    )
    # The builder's rule (model/plugin.py): the child-centroid rule lands 1-2 cm along the axis off
    # (docs/joints.md: noisy right elbow 21.4 against 2.8 mm).
    hinge_radius_m: float = Field(
        0.03,
        ge=0,
        description="a hinge's centre: middle of every frame's CSPs this near its axis (0: the child CSPs' "
        "centroid, the start's rule)",
    )
    warn_shift_mm: float = Field(
        20.0, gt=0, description="warn when the refined joint is this far from the start's (its line, for a hinge)"
    )
    warn_turn_deg: float = Field(5.0, gt=0, description="warn when the refined hinge axis turned this far")


class ArticulatedLmJoint(Stage):
    """A joint refined with the child aligned about it (hinge: shared axis and centre, one angle a frame)."""

    kind = "joints"
    name = "articulated-lm"
    Params = ArticulatedParams
    slots = {"start": "joints"}
    inputs = {
        "motions": Port(RigidMotions, "the parts' free motions (EM's): the parent's are held, the child's start it"),
        "points": Port(SurfacePoints, "every frame's CSPs"),
        "segmentation": Port(Segmentation, "the parts' labels of the CSPs: the child's are aligned"),
        "sequence": Port(MultiViewSequence, "the images the child's CSPs are aligned against"),
    }
    outputs = {
        "joints": Port(Joints, "the refined joint (a hinge's centre on its axis by the start's anchor rule)"),
        "motions": Port(RigidMotions, "the input motions with the child's replaced by the constrained ones"),
        "start": Port(Joints, "the start stage's joint, for comparison"),
    }

    def run(
        self,
        ctx: Context,
        motions: RigidMotions,
        points: SurfacePoints,
        segmentation: Segmentation,
        sequence: MultiViewSequence,
    ) -> dict:
        p: ArticulatedParams = self.params  # type: ignore[assignment]
        names = check_parts(p.joint, p.parent, p.child, motions)
        F = len(motions.frame_names)
        if len(points) != F or len(sequence) != F:
            raise StageError(
                f"joint {p.joint!r}: {len(points)} frames of points and {len(sequence)} of images for {F} of motions"
            )
        try:
            segmentation.check_points(points)
        except ValueError as exc:
            raise StageError(f"joint {p.joint!r}: the segmentation: {exc}") from None
        start = self._start(ctx, motions, points, segmentation, sequence)
        ref = motions.reference_frame
        others = [t for t in range(F) if t != ref]
        csps = [self._child_csps(points, segmentation, t) for t in range(F)]
        if len(csps[ref]) < p.min_points:
            # A refinement, not the estimate: a body model's limb hidden in its reference frame keeps the start.
            ctx.warn(
                f"joint {p.joint!r}: the reference frame {motions.frame_names[ref]!r} has {len(csps[ref])} usable CSPs "
                f"of the child part {names[1]!r}, fewer than {p.min_points}: the start's joint is kept, not refined"
            )
            return {"joints": Joints((start,)), "motions": motions, "start": Joints((start,))}
        P, C = motions.poses[p.parent], motions.poses[p.child]
        rel = np.swapaxes(P[others, :3, :3], 1, 2) @ C[others, :3, :3]  # the child's turn against the parent
        if start.axis is None:
            init = Articulation(start.centre, Rotation.from_matrix(rel).as_rotvec())
        else:
            init = Articulation.hinge(start.centre, start.axis, twist_angles(rel, start.axis))
        frames = [FrameData(csps[t], frame_images(sequence, t).pyramid(p.levels), P[t]) for t in others]
        options = RefineOptions(
            error=ErrorOptions(p.alpha, p.tau),
            loss=p.loss,
            f_scale=p.f_scale,
            levels=p.levels,
            coarse_points=p.coarse_points,
            max_points=p.max_points,
            reweights=p.reweights,
            lm=LMSettings(max_iters=p.max_iters, x_tol=1e-7, f_tol=1e-4),
        )
        # One BLAS thread, as the aligner (align.align_pair): every product here is small.
        with threadpool_limits(limits=1, user_api="blas"):
            refined = refine_articulation(
                init, csps[ref], frame_images(sequence, ref).pyramid(p.levels), frames, options
            )
        poses = motions.poses.copy()
        poses[p.child, others] = P[others] @ refined.articulation.relative()
        residuals = motions.residuals.copy()
        residuals[p.child, others] = refined.frame_rms
        out_motions = RigidMotions(poses, motions.part_names, motions.frame_names, ref, residuals)
        joint = self._joint(refined, motions, poses, points, segmentation, names)
        self._check(ctx, start, joint, refined)
        return {"joints": Joints((joint,)), "motions": out_motions, "start": Joints((start,))}

    def _start(
        self,
        ctx: Context,
        motions: RigidMotions,
        points: SurfacePoints,
        segmentation: Segmentation,
        sequence: MultiViewSequence,
    ) -> Joint:
        p: ArticulatedParams = self.params  # type: ignore[assignment]
        slot = p.start.with_params(parent=p.parent, child=p.child, joint=p.joint)
        stage = ctx.make_stage("joints", slot)
        given = {"motions": motions, "points": points, "segmentation": segmentation, "sequence": sequence}
        found: Joints = ctx.run_stage(stage, **{k: v for k, v in given.items() if k in stage.inputs})["joints"]  # type: ignore[assignment]
        return found[p.joint]

    def _child_csps(self, points: SurfacePoints, segmentation: Segmentation, t: int) -> CSPSet:
        p: ArticulatedParams = self.params  # type: ignore[assignment]
        f = points.frames[t]
        c = CSPSet(f["positions"], f["colors"], f["visible"]).subset(segmentation.labels[t] == p.child)
        return c.subset(c.usable())

    def _joint(
        self,
        refined: Refined,
        motions: RigidMotions,
        poses: np.ndarray,
        points: SurfacePoints,
        segmentation: Segmentation,
        names: tuple[str, str],
    ) -> Joint:
        """The refined joint; a hinge's centre nearest the child CSPs' centroid, every frame's brought back
        by the constrained motions (the start's anchor rule, ``joints/plugin.py``), then with
        ``hinge_radius_m`` the middle of the surface about the axis (``anchor.centre_on_axis``)."""
        p: ArticulatedParams = self.params  # type: ignore[assignment]
        art = refined.articulation
        centre, anchor = art.centre, "none"
        if art.axis is not None:
            X = labelled_points([f["positions"] for f in points.frames], segmentation.labels, poses, p.child)
            centre = centre + float((X.mean(axis=0) - centre) @ art.axis) * art.axis
            anchor = "csp-centroids"
            if p.hinge_radius_m > 0:
                # Every frame's CSPs brought back by the parent's motion: the child's are then turned
                # about the hinge, which keeps each one's place along the axis and distance from it.
                around = to_reference([f["positions"] for f in points.frames], poses[p.parent])
                on_axis = centre_on_axis(centre, art.axis, around, p.hinge_radius_m)
                centre, anchor = on_axis, ("csp-surface" if not np.array_equal(on_axis, centre) else anchor)
        # The free motions' Eq. 8 mismatch at the refined joint: how far they are from it.
        A, b = eq9_system(motions.poses[p.parent], motions.poses[p.child])
        residual = float(np.sqrt(np.mean(frame_residuals_mm(A, b, centre) ** 2)))
        s = svd_fit(poses[p.parent], poses[p.child], rank_tol=1e-6).singular_values
        axis = None if art.axis is None else art.axis.copy()
        rank = 3 if axis is None else 2
        return Joint(p.joint, p.parent, p.child, centre, axis, residual, rank, s, anchor, *names)

    def _check(self, ctx: Context, start: Joint, joint: Joint, refined: Refined) -> None:
        p: ArticulatedParams = self.params  # type: ignore[assignment]
        if refined.cost > refined.start_cost * (1 + 1e-6):
            ctx.warn(
                f"joint {p.joint!r}: the constrained refinement raised the image cost from {refined.start_cost:.4g} "
                f"to {refined.cost:.4g} (+{100 * (refined.cost / refined.start_cost - 1):.1f}%)"
            )
        d = joint.centre - start.centre
        if joint.axis is not None:
            d = d - (d @ joint.axis) * joint.axis  # along the line is the anchor's choice, not the fit's
        shift = float(np.linalg.norm(d) * 1000)
        if shift > p.warn_shift_mm:
            ctx.warn(f"joint {p.joint!r}: the refinement moved the joint {shift:.1f} mm from the start's")
        if joint.axis is not None and start.axis is not None:
            turn = float(np.degrees(np.arccos(min(1.0, abs(float(joint.axis @ start.axis))))))
            if turn > p.warn_turn_deg:
                ctx.warn(f"joint {p.joint!r}: the refinement turned the hinge axis {turn:.1f} deg from the start's")
