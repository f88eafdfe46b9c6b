"""The error of some of the model's points against one frame as a function of some pose DOF.

The residual rows are the project's error model (``aligner.error_model.FrameError``: silhouette
distance and colour, Eq. 1-2) of the selected model points placed by forward kinematics; the
Jacobian chains the error model's d r / d X on the tree's d X / d θ
(``KinematicTree.chain_gradients``). Both are computed together by one compiled loop
(``kernels.pose_rows``, checked against ``FrameError`` and ``chain_gradients`` in the tests).
The LM takes the robust cost's normal equations instead (``normal``: ``kernels.pose_normal``,
never forming J; checked against ``pose_rows`` through ``lm.robustify``). Optional soft joint
limits add one row per limited DOF.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinehull_plugins.aligner.error_model import DEFAULT_ALPHA, DEFAULT_TAU, ErrorOptions
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.lm import LOSSES, robustify

from .kernels import colour_weights, motions_and_screws, pose_normal, pose_rows
from .model import TrackModel
from .visibility import DEFAULT_FACING_DEG

NO_CAPSULES = (np.zeros((0, 2, 3)), np.zeros(0))  # ends, radii: no occlusion test


@dataclass(frozen=True)
class Limits:
    """Soft bounds on single DOF: dof (k,) pose indices, lo, hi (k,) radians (or metres for a
    translation). weight: residual per radian beyond a bound (1000: one degree outside weighs as a
    colour error of 17 units)."""

    dof: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    weight: float = 1000.0


@dataclass(frozen=True)
class FitOptions:
    """alpha, tau, use_color: the error model (``ErrorOptions``). loss, f_scale: robust loss
    (``lm.robustify``; scale in colour units). facing_deg: the visibility rule's largest viewing
    angle; occlusion: also drop the pairs another part's capsule hides (``visibility``).
    limits: soft joint limits or None."""

    alpha: float = DEFAULT_ALPHA
    tau: float = DEFAULT_TAU
    use_color: bool = True
    loss: str = "cauchy"
    f_scale: float = 5.0
    facing_deg: float = DEFAULT_FACING_DEG
    occlusion: bool = True
    limits: Limits | None = None

    @property
    def error(self) -> ErrorOptions:
        return ErrorOptions(self.alpha, self.tau, self.use_color)


class PoseProblem:
    """Residuals (m,) and Jacobian (m, k) of the model points ``points`` (indices into the model's
    flat arrays) against ``frame``, as functions of ``pose[dofs]`` with the other DOF held at ``pose0``.

    The colour weights (visibility and the contour band) are evaluated at ``pose0`` and held, as the
    rigid aligner holds them (``aligner.error_model``). compact: see ``FrameError`` (False: a fixed
    row layout, for finite differences).
    """

    def __init__(
        self,
        model: TrackModel,
        frame: FrameImages,
        pose0: np.ndarray,
        dofs: np.ndarray,
        points: np.ndarray,
        options: FitOptions = FitOptions(),
        compact: bool = True,
    ):
        self.model, self.frame, self.options = model, frame, options
        self.pose0 = np.asarray(pose0, dtype=np.float64)
        self.dofs = np.asarray(dofs, dtype=np.intp)
        if not np.all(np.diff(self.dofs) > 0):
            raise ValueError("dofs must be sorted and unique")
        self.points = np.asarray(points, dtype=np.intp)
        self.part = model.part[self.points]
        self.local = model.local[self.points]
        self.moves = model.tree.dof_parts[:, self.dofs].astype(np.float64)  # (P, k): DOF k moves part p
        C = len(frame.cameras)
        if options.use_color:
            T0 = motions_and_screws(self.pose0, self.dofs[:0], *model.tree_arrays)[0]
            ends, radii = (model.world_capsules(T0), model.capsules[1]) if options.occlusion else NO_CAPSULES
            rig = frame.rig
            wt = colour_weights(
                self.local, model.normals[self.points], self.part, T0, frame.centres, rig.R, rig.T, rig.K2, rig.pp,
                rig.dist, frame.inside_distance, np.cos(np.radians(options.facing_deg)), options.tau, ends, radii,
            ).ravel()  # fmt: skip
            sel = np.flatnonzero(wt > 0)
        else:
            wt, sel = np.zeros(len(self.points) * C), np.zeros(0, np.intp)
        self.weights = wt  # (N * C,) every pair's colour weight, 0 without a colour term
        self.sel_index = np.full(len(wt), -1, dtype=np.intp)  # pair -> its colour pair, for pose_rows
        self.sel_index[sel] = np.arange(len(sel))
        self.sel_weight, self.sel_color = wt[sel], model.rgb[self.points][sel // C]
        self.compact = compact
        self._n_rows = len(wt) + 3 * len(sel)
        lim = options.limits
        if lim is not None:
            keep = np.isin(lim.dof, self.dofs)
            self.lim_col = np.searchsorted(self.dofs, lim.dof[keep])
            self.lim_lo, self.lim_hi, self.lim_w = lim.lo[keep], lim.hi[keep], lim.weight
        else:
            self.lim_col = np.zeros(0, np.intp)

    @property
    def x0(self) -> np.ndarray:
        return self.pose0[self.dofs].copy()

    @property
    def n_rows(self) -> int:
        """Residuals counting the rows left out as 0 (what an RMS divides by)."""
        return self._n_rows

    def pose(self, x: np.ndarray) -> np.ndarray:
        """(n_dof,) the full pose with ``pose[dofs] = x``."""
        p = self.pose0.copy()
        p[self.dofs] = x
        return p

    def place(self, pose: np.ndarray, T: np.ndarray | None = None) -> np.ndarray:
        """World positions (N_sel, 3) of the selected points at ``pose``; T: its ``forward(pose)`` if known."""
        T = self.model.tree.forward(pose) if T is None else T
        return np.einsum("nij,nj->ni", T[self.part, :3, :3], self.local) + T[self.part, :3, 3]

    def _rig_args(self) -> tuple:
        rig, frame = self.frame.rig, self.frame
        return (rig.R, rig.T, rig.K2, rig.pp, rig.dist, frame.distance, frame.images, self.sel_index, self.sel_weight,
                self.sel_color, np.sqrt(self.options.alpha), self.options.tau)  # fmt: skip

    def _motions(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Part motions (P, 4, 4) at ``pose(x)`` and the DOF's screws rot, lin (3, k) (compiled
        ``KinematicTree.forward`` + ``chain_operands``: scipy's rotation conversion was 16% of a fit)."""
        return motions_and_screws(self.pose(x), self.dofs, *self.model.tree_arrays)

    def _limit_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The soft limits' rows (l,) and their Jacobian (l, k) at ``x``."""
        v = x[self.lim_col]
        over = np.maximum(v - self.lim_hi, 0.0) + np.minimum(v - self.lim_lo, 0.0)
        J = np.zeros((len(v), len(self.dofs)))
        J[np.arange(len(v)), self.lim_col] = self.lim_w * (over != 0)
        return self.lim_w * over, J

    def evaluate(self, x: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Plain (not robust) residuals at ``pose(x)`` and their (m, k) Jacobian d r / d x."""
        T, rot, lin = self._motions(x)
        if not jacobian:
            rot = lin = np.zeros((3, 0))
        r, J_rows = pose_rows(self.local, self.part, T, *self._rig_args(), self.compact, jacobian, rot, lin, self.moves)
        J = J_rows if jacobian else None
        if len(self.lim_col):
            r_lim, J_lim = self._limit_rows(x)
            r = np.concatenate([r, r_lim])
            J = None if J is None else np.concatenate([J, J_lim])
        return r, J

    def normal(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The robust cost at ``pose(x)`` and its normal equations ``(JᵀJ, Jᵀr)`` (k, k), (k,) of
        the robust rows (``evaluate``'s rows through ``lm.robustify``) for
        ``lm.levenberg_marquardt_normal``; compiled (``kernels.pose_normal``), no J is formed."""
        opts = self.options
        T, rot, lin = self._motions(x)
        cost, A, g = pose_normal(
            self.local,
            self.part,
            T,
            *self._rig_args(),
            self.compact,
            LOSSES.index(opts.loss),
            opts.f_scale,
            rot,
            lin,
            self.moves,
        )
        if len(self.lim_col):
            r_lim, J_lim = robustify(*self._limit_rows(x), opts.loss, opts.f_scale)
            assert J_lim is not None
            cost, A, g = cost + float(r_lim @ r_lim), A + J_lim.T @ J_lim, g + J_lim.T @ r_lim
        return cost, A, g

    def outside_px(self, x: np.ndarray) -> float:
        """Mean silhouette distance ``D`` (pixels) of the points at ``pose(x)`` over all (point,
        camera) pairs, 0 inside: how far the pose is from fitting the silhouettes."""
        r, _ = self.evaluate(x, False)
        n_sil = len(r) - 3 * len(self.sel_weight) - len(self.lim_col)  # the silhouette rows come first
        return float(r[:n_sil].sum() / np.sqrt(self.options.alpha) / max(1, len(self.sel_index)))

    def point_squares(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Of the residuals ``r`` (``evaluate``'s), per selected point (N,): the sum of its rows'
        squares and its row count (a silhouette row per camera, three per colour pair); and the
        limit rows' squares (l,), DOF ``dofs[lim_col]``. For a problem built with ``compact=False``
        (the rows' fixed layout: the N x C silhouette rows first)."""
        if self.compact:
            raise ValueError("point_squares needs the fixed row layout (compact=False)")
        N, C, V = len(self.points), len(self.frame.cameras), len(self.sel_weight)
        point_of = np.flatnonzero(self.sel_index >= 0) // C  # colour pairs are in pair order
        sq = (r[: N * C].reshape(N, C) ** 2).sum(axis=1)
        sq += np.bincount(point_of, (r[N * C : N * C + 3 * V].reshape(V, 3) ** 2).sum(axis=1), minlength=N)
        return sq, C + 3 * np.bincount(point_of, minlength=N), r[N * C + 3 * V :] ** 2

    def rms(self, x: np.ndarray) -> float:
        """RMS of the plain residuals at ``pose(x)`` (colour units), left-out rows counted as 0: one
        group's error, the tests' reference for ``solve.group_checks``, which computes it for every
        group in one pass."""
        r, _ = self.evaluate(x, False)
        return float(np.sqrt(r @ r / max(1, self.n_rows + len(self.lim_col))))
