"""The ``refiner/scr-tcr`` stage: Eq. 7 for P parts under given part motions, then the spatial
coherency and temporal consistency rules (paper §3.1, step 2 of its EM loop)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import Metrics, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.geometry.rigid import invert, rotation_angle_deg
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.csp.contours import contour_neighbours

from .classify import NEITHER, classify
from .inputs import frame_inputs
from .point_error import part_point_errors
from .rules import apply_rules


def relative_rotation_deg(poses: np.ndarray) -> np.ndarray:
    """(F, F) degrees: from frame t to frame s, the largest rotation of one part relative to another.

    poses: (P, F, 4, 4), ``X_t = poses[p, t] X_ref``. Part p turns frame t into frame s by
    ``R_p[s] R_p[t]^T``; two parts' rotations differ by the angle of ``(R_p[s] R_p[t]^T)^T R_q[s] R_q[t]^T``.
    """
    R = poses[..., :3, :3]
    P, F = R.shape[:2]
    out = np.zeros((F, F))
    # D[p, t, s] = R_p[s] R_p[t]^T
    D = np.einsum("psij,ptkj->ptsik", R, R)
    for a in range(P):
        for b in range(a + 1, P):
            rel = np.einsum("tsji,tsjk->tsik", D[a], D[b])
            out = np.maximum(out, rotation_angle_deg(rel))
    return out


def partner_frames(poses: np.ndarray, min_relative_deg: float = 0.0, drop_still_sides: bool = False) -> list[list[int]]:
    """Per frame t, the frames its CSPs are classified against: after t, then before t (the end
    frames: one of these), each the nearest frame in that direction whose relative part rotation
    from t reaches ``min_relative_deg``, or the one of most relative rotation when none does.

    0 gives the neighbours t+1 and t-1 (the paper's rule). A limb that turns slowly moves too little
    between neighbours for Eq. 7 to tell it from the body: a farther frame, where it has turned
    further, decides it. ``drop_still_sides``: a side where no frame reaches ``min_relative_deg``
    is left out when the other side has one; the parts hardly move apart there, so Eq. 7 decides
    that side's labels on a few pixels or not at all, and TCR turns each disagreement into N (a
    limb that pauses near the end of its swing: frames 17-18 of a noisy knee exercise, 50-60 % N).
    poses (P, F, 4, 4).
    """
    F = poses.shape[1]
    rel = relative_rotation_deg(poses) if min_relative_deg > 0 else np.zeros((F, F))
    out = []
    for t in range(F):
        pick, moved = [], []
        for side in (np.arange(t + 1, F), np.arange(t - 1, -1, -1)):
            if len(side):
                enough = np.flatnonzero(rel[t, side] >= min_relative_deg)
                pick.append(int(side[enough[0]] if len(enough) else side[np.argmax(rel[t, side])]))
                moved.append(len(enough) > 0)
        if drop_still_sides and any(moved):
            pick = [s for s, m in zip(pick, moved) if m]
        out.append(pick)
    return out


def direction_labels(
    csps: list[CSPSet],
    frames: list[FrameImages],
    poses: np.ndarray,
    tau: float,
    rule: str = "margin",
    partners: list[list[int]] | None = None,
) -> list[list[np.ndarray]]:
    """Per frame t, Eq. 7's (N_t,) labels of its CSPs under the part motions to each of its
    ``partners[t]`` frames (``partner_frames``; by default t+1 and t-1, the end frames one of them).

    poses: (P, F, 4, 4), ``X_t = poses[p, t] X_ref``; part p moves frame t's CSPs into frame s by
    ``poses[p, s] poses[p, t]^-1``.
    """
    F = len(frames)
    if F < 2:
        raise ValueError("labels from the neighbouring frames need at least two frames")
    out = []
    for t, partners_t in enumerate(partner_frames(poses) if partners is None else partners):
        labs = []
        for s in partners_t:
            M = np.stack([P[s] @ invert(P[t]) for P in poses])
            labs.append(classify(part_point_errors(csps[t], frames[t], frames[s], M), tau, rule))
        out.append(labs)
    return out


class ScrTcrParams(Params):
    rule: Literal["margin", "ratio"] = Field(
        "margin", description="Eq. 7: least error wins by a margin tau, or is below tau times the second"
    )
    tau: float = Field(10.0, ge=0, description="margin (error units) or ratio (0 < tau < 1) of Eq. 7")
    spatial: bool = Field(True, description="spatial coherency rule: contour neighbours share the label")
    spatial_agree: int = Field(
        2,
        ge=1,
        description="SCR: how many of the point's 2 * spatial_window contour neighbours must share its label "
        "(2 of 2: the paper's)",
    )
    spatial_window: int = Field(
        1, ge=1, description="SCR: contour neighbours looked at on each side of a point (1: the paper's)"
    )
    temporal: bool = Field(True, description="temporal consistency rule: the motions to t-1 and t+1 agree")
    min_relative_deg: float = Field(
        10.0, ge=0, description="classify against the nearest frames where the parts turned this much apart (0: t±1)"
    )
    # On the 18 joint-pipeline runs: noisy N 12.2-19.6 -> 9.7-14.0 %, right within 0.3 points, the
    # joints within the targets (docs/segmentation.md, *Still sides*).
    drop_still_sides: bool = Field(
        True,
        description="TCR: a frame whose later or earlier frames never turn min_relative_deg apart is labelled "
        "from the other side alone, as an end frame is",
    )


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
        if p.spatial_agree > 2 * p.spatial_window:
            raise StageError(
                f"spatial_agree {p.spatial_agree} is more than the {2 * p.spatial_window} neighbours "
                f"of spatial_window {p.spatial_window}"
            )
        if p.rule == "ratio" and not 0 < p.tau < 1:
            raise StageError(f"the ratio rule needs 0 < tau < 1, got {p.tau}")
        csps, frames = frame_inputs(points, sequence)
        partners = partner_frames(motions.poses, p.min_relative_deg, p.drop_still_sides)
        directions = direction_labels(csps, frames, motions.poses, p.tau, p.rule, partners)
        labels = [
            apply_rules(
                d,
                contour_neighbours(f["camera"], f["contour"], f["contour_index"]),
                p.spatial,
                p.temporal,
                p.spatial_agree,
                p.spatial_window,
            )
            for d, f in zip(directions, points.frames)
        ]
        seg = Segmentation.for_points(points, labels, motions.part_names)
        return {"segmentation": seg, "changes": None if segmentation is None else changes(segmentation, seg, points)}


def changes(before: Segmentation, after: Segmentation, points: SurfacePoints) -> Metrics:
    """How many labels of ``points`` differ between two segmentations of them (the EM loop stops
    when none do): scalars labels_changed, changed_share, and the same counting only CSPs that went
    from one part to another (not to or from neither) parts_changed, parts_changed_share; arrays
    changed (F,) per frame."""
    try:
        before.check_points(points)
    except ValueError as exc:
        raise StageError(f"the previous segmentation: {exc}") from None
    per_frame = np.array([int((a != b).sum()) for a, b in zip(before.labels, after.labels)])
    parts = sum(int(((a != b) & (a != NEITHER) & (b != NEITHER)).sum()) for a, b in zip(before.labels, after.labels))
    total = max(int(sum(points.counts())), 1)
    scalars = {
        "labels_changed": int(per_frame.sum()),
        "changed_share": float(per_frame.sum() / total),
        "parts_changed": parts,
        "parts_changed_share": parts / total,
    }
    return Metrics({"scalars": scalars}, {"changed": per_frame})
