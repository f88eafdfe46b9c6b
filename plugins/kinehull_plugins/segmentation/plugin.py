"""The ``initializer/dominant-motion`` stage: a two-part segmentation from the motion of the whole."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.align import AlignOptions
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.error_model import DEFAULT_ERROR, ErrorOptions
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.sequence import align_sequence
from kinehull_plugins.segmentation.inputs import describe_capture, sequence_inputs

from .dominant import dominant_split, typical_outside_px
from .point_error import sequence_point_errors

#: The median CSP this many pixels outside the silhouettes under the dominant motion: it did not fit
#: (the studio's captures: 0, most CSPs land inside every silhouette).
MISFIT_PX = 2.0


class DominantMotionParams(Params):
    part_names: tuple[str, str] = Field(("dominant", "other"), description="names of part 0 and part 1")
    reference: int = Field(0, ge=0, description="reference frame of the dominant motion (when it is estimated)")
    strategy: Literal["chain+refine", "chain", "to-reference"] = Field(
        "chain+refine", description="align_sequence strategy for the dominant motion"
    )
    max_points: int = Field(1500, ge=0, description="random CSPs per frame fitted for the dominant motion (0: all)")
    method: Literal["mad", "quantile"] = Field(
        "mad", description="thresholds: median + k MAD of log error, or quantiles"
    )
    k_dominant: float = Field(2.0, ge=0, description="at or below this threshold: dominant part (MADs or quantile)")
    k_other: float = Field(3.0, ge=0, description="at or above this threshold: the other part (MADs or quantile)")
    min_other_share: float = Field(
        0.02, ge=0, le=1, description="fewer CSPs than this share in the other part is an error (nothing moves)"
    )
    score: Literal["silhouette", "full"] = Field(
        "silhouette", description="error a CSP is scored by: the silhouette term alone (Eq. 2), or colour too"
    )


class DominantMotion(Stage):
    """Two parts from the error of every CSP under the motion of all CSPs (paper §3.2)."""

    kind = "initializer"
    name = "dominant-motion"
    Params = DominantMotionParams
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(RigidMotions, "the dominant motion (its first part); estimated when absent", optional=True),
    }
    outputs = {
        "segmentation": Port(Segmentation, "dominant part 0, other part 1, neither -1"),
        "motions": Port(RigidMotions, "the dominant motion used"),
    }

    def run(
        self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, motions: RigidMotions | None = None
    ) -> dict:
        p: DominantMotionParams = self.params  # type: ignore[assignment]
        F = len(sequence)
        csps, frames = sequence_inputs(points, sequence, "dominant-motion segmentation")
        if motions is None:
            motions = self._dominant_motion(ctx, p, csps, frames, sequence.frame_names)
        elif motions.poses.shape[1] != F:
            raise StageError(f"motions of {motions.poses.shape[1]} frames for a sequence of {F} frames")
        # The silhouette term alone: a still CSP that the moving limb hides in another frame changes
        # colour there but stays inside the silhouettes; only the limb's CSPs leave them
        # (docs/segmentation.md: 41% against 93% of the "other" CSPs on the limb).
        errors = sequence_point_errors(csps, frames, motions.poses[0], ErrorOptions(use_color=p.score == "full"))
        try:
            labels, _ = dominant_split(errors, p.method, p.k_dominant, p.k_other, p.min_other_share)
        except ValueError as exc:
            hint = self._misfit(p, errors, sequence)
            end = "." if hint and not str(exc).endswith(("?", ".")) else ""
            raise StageError(f"{describe_capture(sequence)}: {exc}{end}{hint}") from None
        seg = Segmentation.for_points(points, labels, p.part_names)
        dominant = RigidMotions(
            motions.poses[:1], (p.part_names[0],), motions.frame_names, motions.reference_frame, motions.residuals[:1]
        )
        return {"segmentation": seg, "motions": dominant}

    @staticmethod
    def _misfit(p: DominantMotionParams, errors: list[np.ndarray], sequence: MultiViewSequence) -> str:
        """What to add to a refusal when the dominant motion itself does not fit: a refusal's
        threshold is then in the error units of a failed alignment, which say nothing to a user."""
        if p.score != "silhouette":
            return ""
        px = typical_outside_px(errors, DEFAULT_ERROR.alpha, len(sequence.rig.cameras))
        if not px > MISFIT_PX:
            return ""
        return (
            f" But the dominant motion does not fit the capture: under it the median CSP lands {px:.0f} px "
            f"outside the other frames' silhouettes (RMS over the cameras; where it fits, under {MISFIT_PX:g} px). "
            "Check that the silhouettes show one subject that moves rigidly for the most part, and the calibration."
        )

    @staticmethod
    def _dominant_motion(
        ctx: Context, p: DominantMotionParams, csps: list[CSPSet], frames: list[FrameImages], names: list[str]
    ) -> RigidMotions:
        if p.reference >= len(frames):
            raise StageError(f"reference frame {p.reference} outside 0..{len(frames) - 1}")
        rng = ctx.rng()
        fit = []
        for c in csps:
            keep = np.arange(len(c))
            if 0 < p.max_points < len(keep):
                keep = np.sort(rng.choice(keep, p.max_points, replace=False))
            fit.append(c.subset(keep))
        try:
            poses, _ = align_sequence(
                fit,
                frames,
                p.reference,
                p.strategy,
                progress=lambda done, total, msg: ctx.progress("dominant motion", done, total),
                options=AlignOptions(),
            )
        except ValueError as exc:
            raise StageError(str(exc)) from None
        return RigidMotions(poses[None], ("dominant",), tuple(names), p.reference, np.full((1, len(frames)), np.nan))
