"""One-way rigid fits of many small groups of CSPs at once: a batched Levenberg-Marquardt.

Every group ``g`` of CSPs of a source frame gets its own motion ``M_g`` into a target frame,
minimising the colour + silhouette error (Eq. 1-2) of the group's CSPs moved by ``M_g`` into the
target's images: the aligner's error model (``FrameError``), its colour weights (``pair_weights``)
and robust loss (``robustify``), coarse to fine over image pyramid levels, with the colour weights
re-selected between solves, as ``align_pair`` does for one motion.

Why batched: a group holds 20-60 CSPs, and one group's residual evaluation is numpy overhead
(1.3 ms each, 99% of the old per-group fits' time). Here one evaluation serves all S groups: the
rows of all groups' CSPs in one ``FrameError`` call, each row's Jacobian chained through its
group's motion, the (S, 6, 6) normal equations summed per group with ``bincount``, one batched
solve, and a damping factor, acceptance test and stopping test per group.

One-way (no CSPs of the target frame) because which of them are on the same part is unknown.
Parameters of a step: ``p = (rho * w, tau)`` about the group's current centroid ``c`` (radius
``rho``): ``Y -> R(w) (Y - c) + c + tau``, all six in metres (see ``aligner.two_way``); each
accepted step is composed into ``M_g``, so the Jacobian is always taken at ``p = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import cross_rows
from kinehull_plugins.aligner.align import AlignOptions
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.error_model import FrameError, color_weights
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.lm import robustify

#: (i, j) of the 21 entries of a symmetric 6x6 matrix on and above the diagonal.
_UPPER = np.triu_indices(6)


@dataclass(frozen=True)
class CSPGroups:
    """S groups of CSPs of one frame: csps (M members; a CSP in several groups appears once per
    group), group (M,) int64 group of each member, 0..S-1, each group non-empty."""

    csps: CSPSet
    group: np.ndarray
    n: int

    @staticmethod
    def of(csps: CSPSet, rows: list[np.ndarray]) -> CSPGroups:
        """Groups from (M_g,) CSP row indices per group."""
        members = np.concatenate(rows) if rows else np.zeros(0, np.intp)
        group = np.repeat(np.arange(len(rows)), [len(r) for r in rows])
        return CSPGroups(csps.subset(members), group.astype(np.int64), len(rows))

    def sizes(self) -> np.ndarray:
        """(S,) members per group."""
        return np.bincount(self.group, minlength=self.n)

    def moved(self, motions: np.ndarray) -> np.ndarray:
        """(M, 3) every member moved by its group's motion (motions (S, 4, 4))."""
        M = motions[self.group]
        return np.einsum("mij,mj->mi", M[:, :3, :3], self.csps.positions) + M[:, :3, 3]

    def take(self, which: np.ndarray) -> CSPGroups:
        """The groups ``which`` (k,), renumbered 0..k-1 in that order."""
        return CSPGroups.of(self.csps, [np.flatnonzero(self.group == g) for g in which])

    def shift(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(S,) RMS over each group's members of how far motion a moves them from motion b (both
        (S, 4, 4)), metres."""
        moved = ((self.moved(a) - self.moved(b)) ** 2).sum(1)
        return np.sqrt(np.bincount(self.group, moved, self.n) / np.maximum(self.sizes(), 1))


def group_weights(
    groups: CSPGroups, source: FrameImages, target: FrameImages, motions: np.ndarray, tau: float, visibility: str
) -> np.ndarray:
    """(M, C) colour weights of every member moved by its group's motion (S, 4, 4): ``pair_weights``
    for all groups at once. Under ``"transfer"`` visibility the test is ``transfer_visibility``'s
    with one motion per member: a camera of the target stays in use while it views the member's
    pseudo-normal (the mean direction to the source cameras that saw it), rotated with the member,
    at under 80 degrees."""
    X, vis = groups.csps.positions, groups.csps.visible
    Y = groups.moved(motions)
    if visibility == "transfer":
        src_c = np.stack([c.center for c in source.cameras])
        to_cam = src_c[None] - X[:, None]
        to_cam /= np.linalg.norm(to_cam, axis=2, keepdims=True)
        n = (to_cam * vis[..., None]).sum(1)
        n = np.einsum("mij,mj->mi", motions[groups.group, :3, :3], n)
        tgt_c = np.stack([c.center for c in target.cameras])
        to_tgt = tgt_c[None] - Y[:, None]
        facing = np.einsum("mck,mk->mc", to_tgt, n) > np.cos(np.radians(80.0)) * np.linalg.norm(
            to_tgt, axis=2
        ) * np.linalg.norm(n, axis=1, keepdims=True)
        vis = vis & facing
    elif visibility != "source":
        raise ValueError(f"visibility must be 'transfer' or 'source', not {visibility!r}")
    return color_weights(Y, vis, target, tau)


def group_costs(
    groups: CSPGroups,
    source: FrameImages,
    target: FrameImages,
    motions: np.ndarray,
    options: AlignOptions,
    level: int = 0,
) -> np.ndarray:
    """(S,) robust cost (the fit's objective, colour weights at ``motions``) of each group under its
    motion (S, 4, 4) into ``target`` at pyramid ``level``."""
    src, tgt = source.pyramid(level + 1)[level], target.pyramid(level + 1)[level]
    w = group_weights(groups, src, tgt, motions, options.tau, options.visibility)
    res = FrameError(tgt, groups.csps.colors, w, options.error_options).residuals(groups.moved(motions), False)
    r, _ = robustify(res.r, None, options.loss, options.f_scale)
    return np.bincount(groups.group[res.point], weights=r**2, minlength=groups.n)


@dataclass(frozen=True)
class GroupFit:
    """motions (S, 4, 4) source -> target; cost (S,) robust cost at the finest level; n_evals:
    batched residual evaluations over all solves."""

    motions: np.ndarray
    cost: np.ndarray
    n_evals: int


def _step_motions(motions: np.ndarray, centre: np.ndarray, rho: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(S, 4, 4) ``Delta(step_g) M_g``: a turn by ``step[:, :3] / rho`` about ``centre`` (S, 3), then
    a shift by ``step[:, 3:]``."""
    R = Rotation.from_rotvec(step[:, :3] / rho[:, None]).as_matrix()
    D = np.tile(np.eye(4), (len(motions), 1, 1))
    D[:, :3, :3] = R
    D[:, :3, 3] = centre + step[:, 3:] - np.einsum("sij,sj->si", R, centre)
    return D @ motions


class _Solve:
    """One batched LM solve of the groups in ``active`` at one pyramid level, the colour weights
    held at the starting motions."""

    def __init__(self, groups: CSPGroups, target: FrameImages, weights: np.ndarray, options: AlignOptions):
        self.groups, self.target, self.options, self.weights = groups, target, options, weights
        self.size = np.maximum(groups.sizes(), 1)

    def linearise(
        self, motions: np.ndarray, which: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """At ``motions``, for the groups in ``which`` (S,) bool (zeros elsewhere): per group cost
        (S,), normal matrix A (S, 6, 6), gradient g (S, 6), centroid (S, 3) and RMS radius (S,) of
        the moved members (the next step's pivot). Only those groups' members are evaluated: most
        groups stop within a few steps, and the rest should not pay for them."""
        S = self.groups.n
        rows = np.flatnonzero(which[self.groups.group])
        gr = self.groups.group[rows]
        M = motions[gr]
        Y = np.einsum("mij,mj->mi", M[:, :3, :3], self.groups.csps.positions[rows]) + M[:, :3, 3]
        centre = np.stack([np.bincount(gr, Y[:, k], S) for k in range(3)], axis=1) / self.size[:, None]
        a = Y - centre[gr]
        rho = np.sqrt(np.bincount(gr, (a**2).sum(1), S) / self.size)
        rho = np.where(rho > 0, rho, 1.0)
        error = FrameError(self.target, self.groups.csps.colors[rows], self.weights[rows], self.options.error_options)
        res = error.residuals(Y, True)
        assert res.grad is not None
        row_group = gr[res.point]
        J = np.concatenate([cross_rows(a[res.point], res.grad) / rho[row_group, None], res.grad], axis=1)
        r, Jr = robustify(res.r, J, self.options.loss, self.options.f_scale)
        assert Jr is not None
        # Per-group sums of r^2, of the 21 distinct entries of J^T J and of J^T r in one sparse product.
        i, j = _UPPER
        terms = np.concatenate([(r * r)[:, None], Jr[:, i] * Jr[:, j], Jr * r[:, None]], axis=1)
        m = len(r)
        onehot = sparse.csr_matrix((np.ones(m), (row_group, np.arange(m))), shape=(S, m))
        sums = np.asarray(onehot @ terms)
        A = np.zeros((S, 6, 6))
        A[:, i, j] = sums[:, 1:22]
        A[:, j, i] = sums[:, 1:22]
        return sums[:, 0], A, sums[:, 22:], centre, rho

    def run(self, motions: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """LM from ``motions`` (S, 4, 4) for the groups in ``active`` (S,) bool: the motions, the
        per-group cost, how far each group's members moved in this solve (metres, RMS over the
        group's parameters), and the evaluations."""
        opts = self.options
        cost, A, g, centre, rho = self.linearise(motions, active)
        start = motions.copy()
        lam = np.full(len(motions), 1e-3)
        nu = np.full(len(motions), 2.0)
        moving = active.copy()
        n_evals = 1
        for _ in range(opts.max_iters):
            if not moving.any():
                break
            d = np.diagonal(A, axis1=1, axis2=2)
            damp = lam[:, None] * np.maximum(d, 1e-12 * np.maximum(d.max(axis=1, keepdims=True), 1e-300))
            # Rows of groups not moving are replaced by the identity, so the batched solve never fails.
            M_ = np.where(moving[:, None, None], A + damp[:, :, None] * np.eye(6), np.eye(6))
            step = np.linalg.solve(M_, np.where(moving[:, None], -g, 0.0)[:, :, None])[:, :, 0]
            predicted = -(2 * (g * step).sum(1) + np.einsum("si,sij,sj->s", step, A, step))
            done = moving & ((predicted <= opts.f_tol * cost) | (np.linalg.norm(step, axis=1) < opts.x_tol))
            moving &= ~done
            if not moving.any():
                break
            step[~moving] = 0.0
            trial = _step_motions(motions, centre, rho, step)
            t_cost, t_A, t_g, t_centre, t_rho = self.linearise(trial, moving)
            n_evals += 1
            ratio = np.where(moving, (cost - t_cost) / np.where(moving, predicted, 1.0), 0.0)
            take = moving & (ratio > 0)
            motions = np.where(take[:, None, None], trial, motions)
            cost = np.where(take, t_cost, cost)
            A = np.where(take[:, None, None], t_A, A)
            g = np.where(take[:, None], t_g, g)
            centre = np.where(take[:, None], t_centre, centre)
            rho = np.where(take, t_rho, rho)
            lam = np.where(take, lam * np.maximum(1 / 3, 1 - (2 * ratio - 1) ** 3), np.where(moving, lam * nu, lam))
            nu = np.where(take, 2.0, np.where(moving, nu * 2, nu))
            moving &= lam <= 1e10
        return motions, cost, self.groups.shift(motions, start), n_evals


def fit_groups(
    groups: CSPGroups, source: FrameImages, target: FrameImages, init: np.ndarray, options: AlignOptions
) -> GroupFit:
    """Each group's motion (S, 4, 4) from ``init`` (S, 4, 4), moving its CSPs of ``source`` onto
    ``target``'s silhouettes and colours (one-way Eq. 1-2, see the module docstring).

    Per pyramid level, coarse to fine, up to ``options.reweights`` solves of at most
    ``options.max_iters`` LM steps; a group stops at a level once a solve moves its CSPs less than
    ``options.step_tol * 2**level`` metres RMS.
    """
    motions = np.array(init, dtype=np.float64)
    src_pyr, tgt_pyr = source.pyramid(options.levels), target.pyramid(options.levels)
    n_evals = 0
    cost = np.zeros(groups.n)
    for level in reversed(range(options.levels)):
        active = np.ones(groups.n, bool)
        for _ in range(max(1, options.reweights)):
            w = group_weights(groups, src_pyr[level], tgt_pyr[level], motions, options.tau, options.visibility)
            motions, solved, shift, n = _Solve(groups, tgt_pyr[level], w, options).run(motions, active)
            cost = np.where(active, solved, cost)
            n_evals += n
            active &= shift >= options.step_tol * 2**level
            if not active.any():
                break
    return GroupFit(motions, cost, n_evals)


def repeated(groups: CSPGroups, k: int) -> CSPGroups:
    """The S groups repeated k times: group ``i * S + g`` is a copy of group g."""
    offsets = np.repeat(np.arange(k) * groups.n, len(groups.group))
    index = np.tile(np.arange(len(groups.group)), k)
    return CSPGroups(groups.csps.subset(index), np.tile(groups.group, k) + offsets, k * groups.n)


def continuity_score(
    groups: CSPGroups, cost: np.ndarray, motions: np.ndarray, near: np.ndarray | None, radius: float
) -> np.ndarray:
    """(S,) ``cost`` (S,) of the groups under ``motions`` (S, 4, 4), times ``1 + (d / radius)^2``
    where ``d`` is how far (metres RMS over the members) the motion moves them from ``near``
    (S', 4, 4), tiled over the S groups (``repeated``), ``None``: the cost alone."""
    if near is None or not np.isfinite(radius):
        return cost
    d = groups.shift(motions, np.tile(near, (groups.n // len(near), 1, 1)))
    return cost * (1 + (d / radius) ** 2)


@dataclass(frozen=True)
class Choice:
    """Per group the best of K candidate motions: best (S,) which candidate, cost (S,) its robust cost
    (``group_costs``), score (S,) its ``continuity_score``."""

    best: np.ndarray
    cost: np.ndarray
    score: np.ndarray


def best_candidates(
    groups: CSPGroups,
    source: FrameImages,
    target: FrameImages,
    candidates: np.ndarray,
    options: AlignOptions,
    near: np.ndarray | None = None,
    radius: float = np.inf,
) -> Choice:
    """Per group the candidate motion (of K: (K, S, 4, 4)) of least ``continuity_score`` against ``near``
    (S, 4, 4), its cost and score: the K candidates scored in one batch (``repeated``)."""
    K, S = candidates.shape[:2]
    many = repeated(groups, K)
    flat = candidates.reshape(K * S, 4, 4)
    cost = group_costs(many, source, target, flat, options).reshape(K, S)
    score = continuity_score(many, cost.ravel(), flat, near, radius).reshape(K, S)
    best = np.argmin(score, axis=0)
    every = np.arange(S)
    return Choice(best, cost[best, every], score[best, every])


def fit_best(
    groups: CSPGroups,
    source: FrameImages,
    target: FrameImages,
    starts: np.ndarray,
    options: AlignOptions,
    near: np.ndarray | None = None,
    radius: float = np.inf,
) -> GroupFit:
    """``fit_groups`` from each of K starts (K, S, 4, 4) in one batch; per group the fit of least
    cost (``group_costs`` at the fitted motions, so the K fits are scored with their own colour
    weights alike). Why several starts: a small group's one-way error has local minima a few cm
    apart (the forearm's groups: 3 of 10 fits from 4 cm off stopped at 2-3x the true motion's cost).

    With ``near`` (S, 4, 4), the predicted motion of each group, the cost of a fit that moves the
    group's members ``d`` metres RMS away from the prediction counts ``1 + (d / radius)^2`` times.
    Why: a one-way fit from frame 0 into a frame where the limb lies in front of the body has a
    wrong minimum of *lower* cost than the true motion (the 20-frame elbow, frames 12 and 16: the
    forearm turned end over end, 32-36 cm off, at 0.6-0.7x the true cost with all the forearm's
    CSPs), because the silhouettes no longer hold it. The true motion stays near the prediction
    (6-19 cm off at most in the 8 exercises), that minimum does not.
    """
    K, S = len(starts), groups.n
    fit = fit_groups(repeated(groups, K), source, target, starts.reshape(K * S, 4, 4), options)
    fitted = fit.motions.reshape(K, S, 4, 4)
    choice = best_candidates(groups, source, target, fitted, options, near, radius)
    return GroupFit(fitted[choice.best, np.arange(S)], choice.cost, fit.n_evals)


def adopt_neighbours(
    groups: CSPGroups,
    source: FrameImages,
    target: FrameImages,
    fit: GroupFit,
    neighbours: np.ndarray,
    options: AlignOptions,
    near: np.ndarray | None = None,
    radius: float = np.inf,
) -> np.ndarray:
    """(S, 4, 4) each group's motion after trying its ``neighbours``' (S, k) fitted motions (``fit``):
    a group whose score (``continuity_score``) under a neighbour's motion is lower than under its own
    fit is refitted from that motion, and keeps the refit where it scores lower still.

    Why: a small group's fit from a start 10-28 cm off often stops 4-14 cm from the truth while a
    neighbour on the same limb lands within 1 cm (the right shoulder exercise, frame 1: the arm moves
    19 cm), so a good track spreads to the groups beside it, as the clusters need.
    """
    S, k = neighbours.shape
    if k == 0:
        return fit.motions
    own = continuity_score(groups, fit.cost, fit.motions, near, radius)
    cand = fit.motions[neighbours.T]  # (k, S, 4, 4)
    choice = best_candidates(groups, source, target, cand, options, near, radius)
    better = np.flatnonzero(choice.score < own)
    out = fit.motions.copy()
    if not len(better):
        return out
    sub = groups.take(better)
    refit = fit_groups(sub, source, target, cand[choice.best[better], better], options).motions
    sub_near = None if near is None else near[better]
    keep = best_candidates(sub, source, target, refit[None], options, sub_near, radius).score < own[better]
    out[better[keep]] = refit[keep]
    return out
