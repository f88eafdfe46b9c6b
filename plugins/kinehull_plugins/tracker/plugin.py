"""Tracker stages: the body model fitted to every frame of a capture (paper §4, issue 10)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import BodyModel, MultiViewSequence, Poses
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.aligner.error_model import DEFAULT_ALPHA, DEFAULT_TAU
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.studio.body import BODY_SHAPE

from .inputs import MIN_VIEWS, frame_gaps, frame_numbers, name_frames, skeleton_mismatch
from .model import TrackModel, evenly_spread
from .problem import FitOptions, Limits
from .recovery import RecoveryOptions
from .solve import TRACK_LM, SolveOptions
from .track import TrackOptions, TrackResult, auto_start, track
from .visibility import DEFAULT_FACING_DEG


class TrackerParams(Params):
    initial: Literal["auto", "reference"] = Field(
        "auto",
        description="first frame: 'auto' (subject near the model's pose, anywhere, any heading) or the model's "
        "reference pose; initial_pose overrides both",
    )
    initial_pose: list[float] | None = Field(None, description="explicit first-frame pose (n_dof values, tree layout)")
    headings: int = Field(12, ge=1, description="'auto' start: headings tried about the vertical")
    prediction_gain: float = Field(1.0, ge=0, le=1, description="constant-velocity gain of each frame's initial guess")
    limits_deg: dict[str, tuple[float, float]] = Field(
        default_factory=dict,
        description="soft joint limits by DOF name, e.g. {'left_elbow.flex': [-5, 165]} (degrees; none by default)",
    )
    alpha: float = Field(DEFAULT_ALPHA, gt=0, description="weight of squared silhouette pixels vs colour units")
    tau: float = Field(DEFAULT_TAU, gt=0, description="pixels over which the colour term fades at contours")
    use_color: bool = Field(True, description="False: silhouette term only")
    loss: Literal["linear", "huber", "soft_l1", "cauchy", "arctan"] = Field("cauchy", description="robust loss")
    f_scale: float = Field(5.0, gt=0, description="robust loss scale, colour units")
    facing_deg: float = Field(DEFAULT_FACING_DEG, gt=0, le=90, description="a camera sees a point it faces within this")
    occlusion: bool = Field(True, description="also drop a point's colour term in cameras another part's capsule hides")
    levels: int = Field(2, ge=1, le=4, description="image pyramid levels, coarse to fine")
    reweights: int = Field(2, ge=1, description="solves per level, each re-evaluating the colour weights")
    max_iters: int = Field(20, ge=1, description="LM iterations per solve")
    skip_coarse_px: float = Field(
        0.1, ge=0, description="a group whose prediction fits the silhouettes within this mean px skips the coarse "
        "levels (0: never; 1.4-1.9x faster at the same accuracy on the benchmark clips, with recovery on)",
    )  # fmt: skip
    max_points_per_part: int = Field(0, ge=0, description="evenly spread model points per part (0: all)")
    fps: float = Field(30.0, gt=0, description="the capture's frame rate (exports' frame time)")
    skeleton: Literal["human", "any"] = Field(
        "human",
        description="'human': the model must have the studio's 9-part, 22-DOF skeleton (names, topology, hinges); "
        "'any': track any kinematic tree",
    )
    recovery: bool = Field(
        True,
        description="detect lost limbs (fit error jumps, points outside the silhouettes, silhouette no part "
        "explains) and a lost torso, and re-acquire them, with a warning",
    )
    recovery_error_jump: float = Field(
        RecoveryOptions.error_jump, gt=1, description="a limb is suspect above this multiple of its recent median error"
    )
    recovery_outside_share: float = Field(
        RecoveryOptions.outside_share,
        gt=0,
        description="a limb is also suspect when more than this share of its (point, camera) pairs lie over 2 px "
        "outside the silhouettes (needs no history; 1: off)",
    )
    recovery_bare_share: float = Field(
        RecoveryOptions.bare_share,
        gt=0,
        description="a limb is also suspect when the silhouette no part of the model explains, within its reach, "
        "exceeds this share of its own footprint (a limb lost onto the body; inf: off)",
    )


class _Frames(Sequence):
    """The sequence's frames as ``FrameImages``, built when the tracker reaches them."""

    def __init__(self, sequence: MultiViewSequence):
        self.sequence = sequence

    def __len__(self) -> int:
        return len(self.sequence)

    def __getitem__(self, k):  # type: ignore[override]
        views = self.sequence.frame(k)
        cams = self.sequence.rig.cameras
        return FrameImages.of_views(cams, views.images, views.masks, self.sequence.frame_names[k])


class HierarchicalTracker(Stage):
    """Per frame: the torso's 6 DOF from its CSPs, then each limb's joints together (the paper's)."""

    kind = "tracker"
    name = "hierarchical"
    method = "hierarchical"
    Params = TrackerParams
    inputs = {
        "model": Port(BodyModel, "the subject's body model (tree, parts' CSPs)"),
        "sequence": Port(MultiViewSequence, "the capture to track"),
    }
    outputs = {"poses": Port(Poses, "per frame the model's pose vector, per-limb fit error")}

    def run(self, ctx: Context, model: BodyModel, sequence: MultiViewSequence) -> dict:
        p: TrackerParams = self.params  # type: ignore[assignment]
        _check_inputs(ctx, model, sequence, p.skeleton)
        try:
            tm = _subsampled(TrackModel.of(model), p.max_points_per_part)
        except ValueError as exc:
            raise StageError(f"the body model cannot be tracked: {exc}") from None
        recovery = RecoveryOptions(
            error_jump=p.recovery_error_jump,
            outside_share=p.recovery_outside_share,
            bare_share=p.recovery_bare_share,
            enabled=p.recovery,
        )
        options = TrackOptions(self.method, p.prediction_gain, self._solve_options(tm, p), recovery)
        frames = _Frames(sequence)
        if p.initial_pose is not None:
            if len(p.initial_pose) != tm.tree.n_dof:
                raise StageError(
                    f"initial_pose has {len(p.initial_pose)} values; the model's tree has {tm.tree.n_dof} DOF"
                )
            start = np.array(p.initial_pose)
        elif p.initial == "reference":
            start = tm.reference_pose
        else:
            try:
                start = auto_start(tm, frames[0], p.headings, options.solve)
            except ValueError as exc:
                raise StageError(str(exc)) from None
        names = list(sequence.frame_names)
        numbers = frame_numbers(names)
        result = track(tm, frames, start, options, lambda done, total: ctx.progress("tracking", done, total), numbers)
        for message in result.messages:
            ctx.warn(message)
        _warn_views(ctx, result, names, [c.name for c in sequence.rig.cameras])
        poses = Poses(
            tm.tree,
            tuple(sequence.frame_names),
            result.poses,
            result.limb_names,
            result.limb_error,
            p.fps,
            tm.tips(),
            self.method,
            tuple(result.recoveries),
        )
        return {"poses": poses}

    @staticmethod
    def _solve_options(tm: TrackModel, p: TrackerParams) -> SolveOptions:
        names = tm.tree.dof_names()
        unknown = sorted(set(p.limits_deg) - set(names))
        if unknown:
            raise StageError(f"limits_deg: no DOF {unknown[0]!r} in the model (DOF: {', '.join(names)})")
        limits = None
        if p.limits_deg:
            dof = np.array(sorted(names.index(n) for n in p.limits_deg))
            lo = np.radians([p.limits_deg[names[k]][0] for k in dof])
            hi = np.radians([p.limits_deg[names[k]][1] for k in dof])
            if (lo > hi).any():
                raise StageError("limits_deg: every range must be [low, high] with low <= high")
            limits = Limits(dof, lo, hi)
        fit = FitOptions(p.alpha, p.tau, p.use_color, p.loss, p.f_scale, p.facing_deg, p.occlusion, limits)
        lm = dataclasses.replace(TRACK_LM, max_iters=p.max_iters)
        return SolveOptions(fit, p.levels, p.reweights, skip_coarse_px=p.skip_coarse_px, lm=lm)


class AllAtOnceTracker(HierarchicalTracker):
    """Per frame one LM over every DOF of the model (for comparison with the paper's hierarchy)."""

    name = "all-at-once"
    method = "all-at-once"


def _check_inputs(ctx: Context, model: BodyModel, sequence: MultiViewSequence, skeleton: str) -> None:
    """Errors for a model the tracker cannot use on this capture, warnings for what weakens it."""
    if skeleton == "human":
        differs = skeleton_mismatch(model.tree, BODY_SHAPE)
        if differs:
            raise StageError(
                f"the body model's skeleton is not the human one the tracker expects ({differs}); "
                "set track.skeleton=any to track another tree"
            )
    cams = len(sequence.rig.cameras)
    if cams < MIN_VIEWS:
        raise StageError(f"the capture has {cams} camera(s); tracking needs at least {MIN_VIEWS}")
    if model.n_cameras and cams < model.n_cameras:
        ctx.warn(
            f"the capture has {cams} cameras, fewer than the {model.n_cameras} the body model was built with: "
            "each pose rests on fewer silhouettes, so expect larger errors and more lost limbs"
        )
    for line in frame_gaps(list(sequence.frame_names)):
        ctx.warn(f"{line}: the prediction spans the gap at constant velocity")


def _warn_views(ctx: Context, result: TrackResult, names: list[str], cameras: list[str]) -> None:
    """Warnings naming the frames the subject was out of the capture volume or out of some views."""
    if result.unseen.any():
        ctx.warn(
            f"the subject is out of the capture volume (seen by fewer than {MIN_VIEWS} cameras) in frame(s) "
            f"{name_frames(names, result.unseen)}: no pose there (NaN)"
        )
    for c in np.flatnonzero(result.cut.any(axis=0)):
        ctx.warn(
            f"the subject leaves camera {cameras[c]!r}'s view (its silhouette touches the image border) in "
            f"frame(s) {name_frames(names, result.cut[:, c])}: poses there rest on the other cameras"
        )


def _subsampled(model: TrackModel, n: int) -> TrackModel:
    """``n`` evenly spread points per part (all when 0 or fewer)."""
    if n <= 0:
        return model
    pick = [evenly_spread(len(x), n) for x in model.points]
    return TrackModel(
        model.tree,
        tuple(x[i] for x, i in zip(model.points, pick)),
        tuple(c[i] for c, i in zip(model.colors, pick)),
        model.reference_pose,
    )
