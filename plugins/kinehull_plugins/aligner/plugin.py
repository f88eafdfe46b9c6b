"""Aligner stages: temporal SFS over a whole sequence (paper §2.3), one rigid part."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import MultiViewSequence, RigidMotions, SurfacePoints
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.agreement import silhouette_agreement
from kinehull_plugins.aligner.align import AlignOptions
from kinehull_plugins.aligner.csp_set import MIN_CSPS, CSPSet
from kinehull_plugins.aligner.error_model import DEFAULT_ALPHA, DEFAULT_TAU
from kinehull_plugins.aligner.frame_store import frame_images
from kinehull_plugins.aligner.sequence import align_sequence, pair_order


class TemporalSfsParams(Params):
    reference: int = Field(0, ge=0, description="reference frame: M_ref = identity")
    strategy: Literal["chain+refine", "chain", "to-reference"] = Field(
        "chain+refine", description="chain pairwise (small motions), then re-align each frame to the reference"
    )
    alpha: float = Field(DEFAULT_ALPHA, gt=0, description="weight of squared silhouette pixels vs colour units")
    tau: float = Field(DEFAULT_TAU, gt=0, description="pixels over which the colour term fades at contours")
    loss: Literal["linear", "huber", "soft_l1", "cauchy", "arctan"] = Field("cauchy", description="robust loss")
    f_scale: float = Field(5.0, gt=0, description="robust loss scale, colour units")
    levels: int = Field(2, ge=1, le=5, description="image pyramid levels, coarse to fine")
    coarse_points: int = Field(
        AlignOptions.coarse_points, ge=0, description="CSPs per frame fitted at the coarse levels (0: all)"
    )
    max_iters: int = Field(30, ge=1, description="LM iterations per solve")
    jacobian: Literal["analytic", "numeric"] = Field("analytic", description="Jacobian of the residuals")
    max_points: int = Field(1500, ge=0, description="random subset of CSPs per frame (0: all)")
    min_points: int = Field(MIN_CSPS, ge=3, description="fewer usable CSPs in a frame is an error")
    keep_share: float = Field(
        0.0,
        ge=0,
        lt=1,
        description="with initial motions given, a frame keeps its initial pose unless the alignment lowers "
        "the cost by at least this share (0: off)",
    )
    min_agreement: float = Field(
        0.95, ge=0, le=1, description="warn when fewer reference CSPs than this land in a frame's silhouettes"
    )


class TemporalSfsLm(Stage):
    """6-DOF motion of every frame by Levenberg-Marquardt on the two-way colour + silhouette error."""

    kind = "aligner"
    name = "temporal-sfs-lm"
    Params = TemporalSfsParams
    error = "full"
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(
            RigidMotions, "initial poses (first part; same reference): each frame is aligned once", optional=True
        ),
    }
    outputs = {"motions": Port(RigidMotions, "X_t = M_t X_ref for the one rigid part")}

    def run(
        self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, motions: RigidMotions | None = None
    ) -> dict:
        p: TemporalSfsParams = self.params  # type: ignore[assignment]
        F = len(sequence)
        if len(points) != F:
            raise StageError(f"{len(points)} frames of points for a sequence of {F} frames")
        if p.reference >= F:
            raise StageError(f"reference frame {p.reference} outside 0..{F - 1}")
        if motions is not None and (motions.poses.shape[1] != F or motions.reference_frame != p.reference):
            raise StageError(
                f"initial motions of {motions.poses.shape[1]} frames, reference {motions.reference_frame}, for "
                f"{F} frames and reference {p.reference}"
            )
        rng = ctx.rng()
        csps = []
        for f in points.frames:
            keep = np.arange(len(f["positions"]))
            if 0 < p.max_points < len(keep):
                keep = np.sort(rng.choice(keep, p.max_points, replace=False))
            csps.append(CSPSet(f["positions"][keep], f["colors"][keep], f["visible"][keep]))
        frames = [frame_images(sequence, k) for k in range(F)]
        try:
            poses, infos = align_sequence(
                csps,
                frames,
                p.reference,
                p.strategy,
                progress=lambda done, total, msg: ctx.progress("aligning", done, total),
                options=AlignOptions(
                    alpha=p.alpha,
                    tau=p.tau,
                    error=self.error,
                    jacobian=p.jacobian,
                    loss=p.loss,
                    f_scale=p.f_scale,
                    levels=p.levels,
                    coarse_points=p.coarse_points,
                    max_iters=p.max_iters,
                    min_csps=p.min_points,
                    keep_share=p.keep_share,
                ),
                init=None if motions is None else motions.poses[0],
            )
        except ValueError as exc:
            raise StageError(str(exc)) from None
        residuals = np.full((1, F), np.nan)
        residuals[0, p.reference] = 0.0
        # Every strategy ends with one alignment per frame in pair order: those set the poses.
        order = pair_order(F, p.reference)
        for (_, t), info in zip(order, infos[len(infos) - len(order) :]):
            residuals[0, t] = info.rms
        # LM reports success at any local minimum: check the result against the silhouettes, which
        # every surface point of the object must project into.
        ref = csps[p.reference]
        agreement = [silhouette_agreement(ref, frames[t], poses[t]) for t in range(F)]
        bad = [f"{sequence.frame_names[t]} ({a:.0%})" for t, a in enumerate(agreement) if a < p.min_agreement]
        if bad:
            ctx.warn(f"alignment probably failed (reference CSPs inside the silhouettes) in frame(s): {', '.join(bad)}")
        out = RigidMotions(poses[None], ("object",), tuple(sequence.frame_names), p.reference, residuals)
        return {"motions": out}


class SilhouetteLm(TemporalSfsLm):
    """The same alignment with the silhouette term only (Eq. 2): no colour, for comparison."""

    name = "silhouette-lm"
    error = "silhouette"
