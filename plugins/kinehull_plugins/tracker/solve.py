"""One frame's pose: Levenberg-Marquardt on the error model, group by group, coarse to fine."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.lm import LMSettings, levenberg_marquardt_normal

from .groups import Group
from .model import TrackModel
from .problem import FitOptions, PoseProblem

#: The LM's stopping rule per solve: a predicted decrease under 3e-4 of the cost, or a step under
#: 3e-4 (rad / m). Its convergence is linear in the tail (each step a third of the last; the
#: sampled images' Jacobian is piecewise), and 1e-4 / 1e-6 spent 16-19% more evaluations on the
#: benchmark clips for joint errors within 0.06 mm (docs/tracker_speed.md).
TRACK_LM = LMSettings(max_iters=20, f_tol=3e-4, x_tol=3e-4)


@dataclass(frozen=True)
class SolveOptions:
    """levels: image pyramid levels, coarse to fine. reweights: solves per level and group, each
    holding the colour weights (visibility) of its starting pose; a level stops once a solve moves
    the DOF less than ``step_tol`` (radians / metres, norm). skip_coarse_px: a group whose starting
    pose already puts its points within this mean distance (pixels of the finest level, over its
    (point, camera) pairs) of the silhouettes is fitted at the finest level only (0: never skip;
    the coarse levels widen the basin for a prediction that missed, they refine nothing).
    reweight_tol: a level's next solve is skipped when the colour weights at the pose reached
    differ from those the last solve held by less than this share (sum of |change| over sum of
    weights; 0: always solve again): under near-equal weights it ends where the last one did.
    lm: the LM's settings."""

    fit: FitOptions = field(default_factory=FitOptions)
    levels: int = 2
    reweights: int = 2
    step_tol: float = 1e-3
    skip_coarse_px: float = 0.1
    reweight_tol: float = 0.05
    lm: LMSettings = field(default_factory=lambda: TRACK_LM)


DEFAULT_SOLVE = SolveOptions()


@dataclass
class FrameFit:
    """pose (n_dof,); n_evals: residual evaluations over all solves."""

    pose: np.ndarray
    n_evals: int = 0


def part_points(model: TrackModel, parts: np.ndarray) -> np.ndarray:
    """Indices of the model's points on the given parts."""
    return np.flatnonzero(np.isin(model.part, parts))


def fit_frame(
    model: TrackModel, frame: FrameImages, pose0: np.ndarray, groups: Sequence[Group], options: SolveOptions
) -> FrameFit:
    """Fit the groups one after the other (each starting from the previous groups' result)."""
    pose = np.asarray(pose0, dtype=np.float64).copy()
    out = FrameFit(pose)
    for group in groups:
        pts = part_points(model, group.parts)
        fits = False
        if options.levels > 1 and options.skip_coarse_px > 0:
            # The test needs the silhouette rows only: no colour weights, no colour rows.
            check = PoseProblem(model, frame, pose, group.dofs, pts, replace(options.fit, use_color=False))
            out.n_evals += 1
            fits = check.outside_px(check.x0) <= options.skip_coarse_px
        for level in [0] if fits else reversed(range(options.levels)):
            pose = _refine(model, frame.pyramid(level + 1)[level], pose, group, pts, level, options, out)
    out.pose = pose
    return out


def _refine(
    model: TrackModel,
    frame: FrameImages,
    pose: np.ndarray,
    group: Group,
    pts: np.ndarray,
    level: int,
    options: SolveOptions,
    out: FrameFit,
) -> np.ndarray:
    """One pyramid level of a group's fit: up to ``reweights`` solves; counts the evaluations in
    ``out``."""
    held = None
    for _ in range(max(1, options.reweights)):
        prob = PoseProblem(model, frame, pose, group.dofs, pts, options.fit)
        if held is not None and _weight_change(held, prob) < options.reweight_tol:
            break
        held = prob
        res = levenberg_marquardt_normal(prob.normal, prob.x0, options.lm)
        out.n_evals += res.n_evals
        step = float(np.linalg.norm(res.x - prob.x0))
        pose = prob.pose(res.x)
        if step < options.step_tol * 2**level:
            break
    return pose


def _weight_change(a: PoseProblem, b: PoseProblem) -> float:
    """How much the colour weights of two problems over the same points differ: sum |w_a - w_b|
    over sum w_a."""
    return float(np.abs(a.weights - b.weights).sum() / max(a.weights.sum(), 1e-12))


@dataclass(frozen=True)
class GroupChecks:
    """Per group at one pose: error (G,) RMS residual (colour units, its soft limits' rows
    included); outside (G,) share of its (point, camera) pairs more than the given pixels outside
    the silhouettes."""

    error: np.ndarray
    outside: np.ndarray


def group_checks(
    model: TrackModel,
    frame: FrameImages,
    pose: np.ndarray,
    groups: Sequence[Group],
    options: FitOptions,
    outside_px: float = np.inf,
) -> GroupChecks:
    """Both figures of each group at ``pose``, colour weights at ``pose``, from one residual
    evaluation over all the groups' points: a point's rows and colour weights do not depend on the
    group it is counted in."""
    parts = np.unique(np.concatenate([g.parts for g in groups]))
    dofs = np.unique(np.concatenate([g.dofs for g in groups]))
    prob = PoseProblem(model, frame, pose, dofs, part_points(model, parts), options, compact=False)
    r, _ = prob.evaluate(prob.x0, False)
    sq, rows, lim_sq = prob.point_squares(r)
    N, C = len(prob.points), len(frame.cameras)
    out_pairs = (r[: N * C].reshape(N, C) > outside_px * np.sqrt(options.alpha)).sum(axis=1)
    lim_dof = prob.dofs[prob.lim_col]
    error, outside = np.empty(len(groups)), np.empty(len(groups))
    for g, group in enumerate(groups):
        on, lim = np.isin(prob.part, group.parts), np.isin(lim_dof, group.dofs)
        error[g] = np.sqrt((sq[on].sum() + lim_sq[lim].sum()) / max(1, rows[on].sum() + lim.sum()))
        outside[g] = out_pairs[on].sum() / max(1, on.sum() * C)
    return GroupChecks(error, outside)


def group_errors(
    model: TrackModel, frame: FrameImages, pose: np.ndarray, groups: Sequence[Group], options: FitOptions
) -> np.ndarray:
    """(G,) each group's RMS error at ``pose`` (``group_checks``)."""
    return group_checks(model, frame, pose, groups, options).error
