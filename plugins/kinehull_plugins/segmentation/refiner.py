"""The ``refiner/scr-tcr`` stage: Eq. 7 for P parts under given part motions, then the spatial
coherency and temporal consistency rules (paper §3.1, step 2 of its EM loop)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import Metrics, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.geometry.rigid import invert
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.csp.contours import contour_neighbours

from .classify import classify
from .inputs import frame_inputs
from .point_error import part_point_errors
from .rules import apply_rules


def direction_labels(
    csps: list[CSPSet], frames: list[FrameImages], poses: np.ndarray, tau: float, rule: str = "margin"
) -> list[list[np.ndarray]]:
    """Per frame t, Eq. 7's (N_t,) labels of its CSPs under the part motions to t+1, then to t-1
    (the end frames: the one neighbour).

    poses: (P, F, 4, 4), ``X_t = poses[p, t] X_ref``; part p moves frame t's CSPs into frame s by
    ``poses[p, s] poses[p, t]^-1``.
    """
    F = len(frames)
    if F < 2:
        raise ValueError("labels from the neighbouring frames need at least two frames")
    out = []
    for t in range(F):
        labs = []
        for s in (t + 1, t - 1):
            if 0 <= s < F:
                M = np.stack([P[s] @ invert(P[t]) for P in poses])
                labs.append(classify(part_point_errors(csps[t], frames[t], frames[s], M), tau, rule))
        out.append(labs)
    return out


class ScrTcrParams(Params):
    rule: Literal["margin", "ratio"] = Field(
        "margin", description="Eq. 7: least error wins by a margin tau, or is below tau times the second"
    )
    tau: float = Field(10.0, ge=0, description="margin (error units) or ratio (0 < tau < 1) of Eq. 7")
    spatial: bool = Field(True, description="spatial coherency rule: both contour neighbours share the label")
    temporal: bool = Field(True, description="temporal consistency rule: the motions to t-1 and t+1 agree")


class ScrTcr(Stage):
    """Labels from Eq. 7 under every part's motion, cleaned by the SCR and TCR rules (paper §3.1)."""

    kind = "refiner"
    name = "scr-tcr"
    Params = ScrTcrParams
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(RigidMotions, "every part's motion over all frames"),
        "segmentation": Port(Segmentation, "the previous labels, only to report how many changed", optional=True),
    }
    outputs = {
        "segmentation": Port(Segmentation, "part index per CSP of every frame, neither -1"),
        "changes": Port(Metrics, "labels changed from the previous segmentation (when given)", optional=True),
    }

    def run(
        self,
        ctx: Context,
        points: SurfacePoints,
        sequence: MultiViewSequence,
        motions: RigidMotions,
        segmentation: Segmentation | None = None,
    ) -> dict:
        p: ScrTcrParams = self.params  # type: ignore[assignment]
        F = len(sequence)
        if len(points) != F or motions.poses.shape[1] != F:
            raise StageError(
                f"{len(points)} frames of points, {motions.poses.shape[1]} of motions, {F} in the sequence"
            )
        if F < 2:
            raise StageError("the refiner needs at least two frames")
        if p.rule == "ratio" and not 0 < p.tau < 1:
            raise StageError(f"the ratio rule needs 0 < tau < 1, got {p.tau}")
        csps, frames = frame_inputs(points, sequence)
        directions = direction_labels(csps, frames, motions.poses, p.tau, p.rule)
        labels = [
            apply_rules(d, contour_neighbours(f["camera"], f["contour"], f["contour_index"]), p.spatial, p.temporal)
            for d, f in zip(directions, points.frames)
        ]
        seg = Segmentation.for_points(points, labels, motions.part_names)
        return {"segmentation": seg, "changes": None if segmentation is None else changes(segmentation, seg, points)}


def changes(before: Segmentation, after: Segmentation, points: SurfacePoints) -> Metrics:
    """How many labels of ``points`` differ between two segmentations of them (the EM loop stops
    when none do): scalars labels_changed, changed_share; arrays changed (F,) per frame."""
    try:
        before.check_points(points)
    except ValueError as exc:
        raise StageError(f"the previous segmentation: {exc}") from None
    per_frame = np.array([int((a != b).sum()) for a, b in zip(before.labels, after.labels)])
    total = max(int(sum(points.counts())), 1)
    scalars = {"labels_changed": int(per_frame.sum()), "changed_share": float(per_frame.sum() / total)}
    return Metrics({"scalars": scalars}, {"changed": per_frame})
