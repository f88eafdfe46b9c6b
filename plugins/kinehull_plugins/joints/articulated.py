"""A joint refined against the images with the articulation as a constraint (plain arrays, no framework).

The joint stages of ``solve.py`` find a joint from the two parts' *free* per-frame motions (Eq. 8-9).
Near full flexion the free 6-DOF alignment of a forearm can end turned 5-35 degrees off the hinge
about the elbow, at a lower error than the truth (docs/joints.md): the free motion is the limit, not
the joint solve. Here the child's motion is tied to the joint,

    C_t = P_t K_t,   K_t = T(c) R_t T(-c)   (parent's reference-frame coordinates),

with the parent's motions ``P_t`` held fixed, one centre ``c`` shared by every frame and ``R_t`` a
rotation about the hinge axis ``a`` (shared, 2 DOF on the sphere) by one angle ``θ_t`` per frame,
or a free rotation per frame for a ball joint. The cost is the rigid aligner's own: Eq. 4, the
child's CSPs of the reference frame moved into frame t's images and frame t's child CSPs moved back
into the reference's (``aligner/error_model.py``), with its robust loss, summed over the frames and
minimised for all the parameters at once by Levenberg-Marquardt.

Each frame's residual rows give a (m, 6) Jacobian with respect to a twist of ``K_t`` (``FrameTerm``);
only its 6 x 6 normal matrix is kept, and the small twist-per-parameter matrices
(``Articulation.twists``) chain it to the shared and per-frame parameters.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import cross_rows, invert, right_jacobian, skew
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.error_model import ErrorOptions, FrameError
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.lm import LMSettings, levenberg_marquardt_normal, robustify
from kinehull_plugins.aligner.visibility import pair_weights


def twist_angles(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(F,) angle (radians) of each rotation R (F, 3, 3)'s twist about the unit ``axis`` (3,): the
    hinge angle nearest it (swing-twist split)."""
    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w), q and -q the same rotation
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)  # w >= 0: the angle within (-pi, pi]
    return 2 * np.arctan2(q[:, :3] @ axis, q[:, 3])


def _normal_basis(a: np.ndarray) -> np.ndarray:
    """(3, 2) two unit vectors orthogonal to the unit ``a`` (3,) and to each other."""
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, e)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(a, e1)], axis=1)


@dataclass(frozen=True)
class Articulation:
    """The child's motions relative to its parent, in the reference frame: a centre and one rotation
    per frame about it.

    centre: (3,) metres. rotvecs: (T, 3) rotation vectors of ``R_t``. axis: (3,) unit hinge axis
    (then ``rotvecs = angles * axis``) or None (a ball joint: free rotations).

    ``at(x)`` is the articulation moved by parameters x: ``[s (2), u (2), dθ (T)]`` for a hinge (the
    centre ``c + B s`` and the axis ``normalise(a + B u)``, B an orthonormal basis of the axis' normal
    plane: a hinge's centre slides along its axis without changing a motion, so it is not a parameter),
    ``[dc (3), dφ (3T)]`` for a ball; x = 0 is this articulation.
    """

    centre: np.ndarray
    rotvecs: np.ndarray
    axis: np.ndarray | None = None
    basis: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        basis = np.zeros((3, 0)) if self.axis is None else _normal_basis(self.axis)
        object.__setattr__(self, "basis", basis)

    @classmethod
    def hinge(cls, centre: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> Articulation:
        a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
        return cls(np.asarray(centre, dtype=np.float64), np.outer(angles, a), a)

    @property
    def n_frames(self) -> int:
        return len(self.rotvecs)

    @property
    def n_params(self) -> int:
        return 4 + self.n_frames if self.axis is not None else 3 + 3 * self.n_frames

    @property
    def angles(self) -> np.ndarray:
        """(T,) hinge angles (radians); a hinge only."""
        assert self.axis is not None
        return self.rotvecs @ self.axis

    def at(self, x: np.ndarray) -> Articulation:
        if self.axis is None:
            return replace(self, centre=self.centre + x[:3], rotvecs=self.rotvecs + x[3:].reshape(-1, 3))
        B = self.basis
        return Articulation.hinge(self.centre + B @ x[:2], self.axis + B @ x[2:4], self.angles + x[4:])

    def relative(self) -> np.ndarray:
        """(T, 4, 4) ``K_t = T(c) R_t T(-c)``."""
        R = Rotation.from_rotvec(self.rotvecs).as_matrix()
        K = np.tile(np.eye(4), (self.n_frames, 1, 1))
        K[:, :3, :3] = R
        K[:, :3, 3] = self.centre - R @ self.centre
        return K

    def twists(self) -> np.ndarray:
        """(T, 6, n) d(twist of K_t)/dx at x = 0: rows (ω, v) of ``δK K⁻¹ X = ω × X + v``.

        ``ω = J_l(φ_t) dφ_t`` (left Jacobian of SO(3), ``J_l(φ) = J_r(-φ)``) and
        ``v = (I - R_t) dc - ω × c``: the rotation is about the moving centre."""
        T, n = self.n_frames, self.n_params
        R = Rotation.from_rotvec(self.rotvecs).as_matrix()
        Jl = right_jacobian(-self.rotvecs)  # (T, 3, 3)
        dphi = np.zeros((T, 3, n))  # d φ_t / d x
        if self.axis is None:
            dphi[:, :, 3:] = np.einsum("ij,tk->tikj", np.eye(3), np.eye(T)).reshape(T, 3, 3 * T)
            dc = np.eye(3)
        else:
            a, B, th = self.axis, self.basis, self.angles
            dphi[:, :, 2:4] = th[:, None, None] * B  # d normalise(a + B u) / du = B at u = 0
            dphi[np.arange(T), :, 4 + np.arange(T)] = a
            dc = B
        D = np.zeros((T, 6, n))
        D[:, :3] = Jl @ dphi
        D[:, 3:, : dc.shape[1]] = (np.eye(3) - R) @ dc
        D[:, 3:] += skew(self.centre) @ D[:, :3]  # - ω × c = c × ω
        return D


@dataclass(frozen=True)
class FrameNormal:
    """One frame's robust cost, 6 x 6 normal matrix ``J6ᵀJ6`` and gradient ``J6ᵀr`` in the twist of K_t."""

    cost: float
    A: np.ndarray
    g: np.ndarray


class FrameTerm:
    """Eq. 4 for the child in one frame t, as a function of ``K_t`` with the parent's ``P_t`` fixed.

    reference, current: the child's CSPs (``CSPSet``) of the reference frame and of frame t;
    f_ref, f_t: their frames' images (one pyramid level); P: (4, 4) the parent's motion into t;
    K0: (4, 4) the starting ``K_t``, where the colour weights are evaluated and held (as the aligner
    holds them, ``two_way.TwoWayProblem``). Forward CSPs ``P K X_ref`` go into f_t, backward
    ``K⁻¹ P⁻¹ X_t`` into f_ref.
    """

    def __init__(
        self,
        reference: CSPSet,
        f_ref: FrameImages,
        current: CSPSet,
        f_t: FrameImages,
        P: np.ndarray,
        K0: np.ndarray,
        options: ErrorOptions,
        loss: str,
        f_scale: float,
        visibility: str = "transfer",
    ):
        self.P, self.loss, self.f_scale = P, loss, f_scale
        self.X = reference.positions
        self.W = (current.positions - P[:3, 3]) @ P[:3, :3]  # P⁻¹ X_t
        C0 = P @ K0
        self.forward = FrameError(
            f_t, reference.colors, pair_weights(reference, f_ref, f_t, C0, options.tau, visibility), options
        )
        self.backward = FrameError(
            f_ref, current.colors, pair_weights(current, f_t, f_ref, invert(C0), options.tau, visibility), options
        )

    @property
    def n_rows(self) -> int:
        """Residuals of Eq. 4 counting the rows left out as 0 (``FrameError.n_rows``)."""
        return self.forward.n_rows + self.backward.n_rows

    def _moved(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N_ref, 3) ``K X_ref`` (the parent's reference coordinates) and (N_t, 3) ``K⁻¹ P⁻¹ X_t``."""
        return self.X @ K[:3, :3].T + K[:3, 3], (self.W - K[:3, 3]) @ K[:3, :3]

    def normal(self, K: np.ndarray) -> FrameNormal:
        """The robust cost and its normal equations at ``K`` (4, 4)."""
        RP, RK = self.P[:3, :3], K[:3, :3]
        Q, Z = self._moved(K)
        fwd = self.forward.residuals(Q @ RP.T + self.P[:3, 3])
        bwd = self.backward.residuals(Z)
        assert fwd.grad is not None and bwd.grad is not None
        gP = fwd.grad @ RP  # rows Rₚᵀ g: δ(P K X) = Rₚ (ω × K X + v)
        h = bwd.grad @ RK.T  # rows R_K g: δ(K⁻¹ W) = -R_Kᵀ (ω × W + v)
        J = np.concatenate(
            [
                np.concatenate([cross_rows(Q[fwd.point], gP), gP], axis=1),
                np.concatenate([cross_rows(h, self.W[bwd.point]), -h], axis=1),
            ]
        )
        r, Jr = robustify(np.concatenate([fwd.r, bwd.r]), J, self.loss, self.f_scale)
        assert Jr is not None
        return FrameNormal(float(r @ r), Jr.T @ Jr, Jr.T @ r)

    def cost(self, K: np.ndarray) -> float:
        """The robust cost alone at ``K`` (4, 4)."""
        Q, Z = self._moved(K)
        r = np.concatenate(
            [self.forward.residuals(Q @ self.P[:3, :3].T + self.P[:3, 3], False).r, self.backward.residuals(Z, False).r]
        )
        rr = robustify(r, None, self.loss, self.f_scale)[0]
        return float(rr @ rr)


@dataclass(frozen=True)
class FrameData:
    """What one frame t (not the reference) brings: the child's CSPs, its images as a pyramid
    (finest first) and the parent's motion P (4, 4) into it."""

    csps: CSPSet
    pyramid: Sequence[FrameImages]
    parent: np.ndarray


@dataclass(frozen=True)
class RefineOptions:
    """levels: image pyramid levels, coarse to fine; coarse_points / max_points: CSPs a frame at the
    coarse levels / at the finest (evenly spread; 0 = all); reweights: solves per level, each
    holding the colour weights of its start; step_tol: a level stops once a solve moves the centre
    and the child's points (RMS radius) less than this (metres); error, loss, f_scale, visibility:
    the aligner's (``aligner.align.AlignOptions``); lm: each solve's Levenberg-Marquardt settings."""

    error: ErrorOptions = ErrorOptions()
    loss: str = "cauchy"
    f_scale: float = 5.0
    visibility: str = "transfer"
    levels: int = 2
    coarse_points: int = 500
    max_points: int = 1500
    reweights: int = 3
    step_tol: float = 2e-4
    lm: LMSettings = LMSettings(max_iters=30, x_tol=1e-7, f_tol=1e-4)


@dataclass(frozen=True)
class Refined:
    """articulation: the result; start_cost / cost: the summed robust cost of the start and of the
    result, both with the colour weights of the last solve (the same error); frame_costs: (T,) the
    result's per frame; frame_rms: (T,) ``sqrt(cost / residuals)`` per frame (as the aligner's
    residuals); solves: LM solves run; n_evals: cost evaluations (each with normals)."""

    articulation: Articulation
    start_cost: float
    cost: float
    frame_costs: np.ndarray
    frame_rms: np.ndarray
    solves: int
    n_evals: int


def _subset(c: CSPSet, n: int) -> CSPSet:
    return c.spread_subset(n) if n > 0 else c


def refine_articulation(
    start: Articulation,
    reference: CSPSet,
    ref_pyramid: Sequence[FrameImages],
    frames: Sequence[FrameData],
    options: RefineOptions = RefineOptions(),
) -> Refined:
    """The articulation minimising the summed Eq. 4 cost of the child over ``frames``, from ``start``.

    reference: the child's CSPs of the reference frame; ref_pyramid: its images, finest first
    (at least ``options.levels``); frames: T ``FrameData``, one per row of ``start.rotvecs``.
    """
    if len(frames) != start.n_frames:
        raise ValueError(f"{len(frames)} frames for an articulation of {start.n_frames}")
    radius = float(np.sqrt(((reference.positions - start.centre) ** 2).sum(1).mean()))
    art, solves, n_evals = start, 0, 0
    terms: list[FrameTerm] = []
    for level in reversed(range(options.levels)):
        n = options.coarse_points if level > 0 else options.max_points
        ref = _subset(reference, n)
        for _ in range(max(1, options.reweights)):
            K0 = art.relative()
            terms = [
                FrameTerm(
                    ref,
                    ref_pyramid[level],
                    _subset(f.csps, n),
                    f.pyramid[level],
                    f.parent,
                    K0[t],
                    options.error,
                    options.loss,
                    options.f_scale,
                    options.visibility,
                )
                for t, f in enumerate(frames)
            ]
            res = levenberg_marquardt_normal(_normal_equations(art, terms), np.zeros(art.n_params), options.lm)
            solves, n_evals = solves + 1, n_evals + res.n_evals
            new = art.at(res.x)
            moved = _moved_m(art, new, radius)
            art = new
            if moved < options.step_tol * 2**level:
                break
    start_K, end_K = start.relative(), art.relative()
    frame_costs = np.array([term.cost(K) for term, K in zip(terms, end_K)])
    start_cost = float(sum(term.cost(K) for term, K in zip(terms, start_K)))
    rms = np.sqrt(frame_costs / np.maximum(1, [term.n_rows for term in terms]))
    return Refined(art, start_cost, float(frame_costs.sum()), frame_costs, rms, solves, n_evals)


def _moved_m(a: Articulation, b: Articulation, radius: float) -> float:
    """How far (metres) b's centre is from a's, or its rotations move points ``radius`` from it,
    whichever is more: the step test of ``refine_articulation``."""
    spin = (Rotation.from_rotvec(b.rotvecs) * Rotation.from_rotvec(a.rotvecs).inv()).magnitude()
    return max(float(np.linalg.norm(b.centre - a.centre)), radius * float(spin.max(initial=0.0)))


def _normal_equations(art: Articulation, terms: Sequence[FrameTerm]):
    """x -> (cost, JᵀJ, Jᵀr) of the summed frame costs at ``art.at(x)``: each frame's 6 x 6 normals
    chained through its twist matrix (n x 6), ``Dᵀ A D`` and ``Dᵀ g``."""

    def fun(x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        moved = art.at(x)
        K, D = moved.relative(), _twists_at(art, moved, x)
        n = art.n_params
        A, g, cost = np.zeros((n, n)), np.zeros(n), 0.0
        for t, term in enumerate(terms):
            nt = term.normal(K[t])
            cost += nt.cost
            A += D[t].T @ nt.A @ D[t]
            g += D[t].T @ nt.g
        return cost, A, g

    return fun


def _twists_at(base: Articulation, moved: Articulation, x: np.ndarray) -> np.ndarray:
    """(T, 6, n) d(twist of K_t)/dx at x, for parameters measured from ``base``: ``moved.twists()``
    (the Jacobian at moved's own zero) times d(moved's parameters)/d(base's), which is the identity
    except for a hinge's centre and axis, whose normal-plane basis B turns with the axis."""
    D = moved.twists()
    if base.axis is None:
        return D
    assert moved.axis is not None
    Bm, Bb = moved.basis, base.basis
    # Centre: a step along the moved axis changes no K, so only its part in moved's plane counts.
    D[:, :, 0:2] = D[:, :, 0:2] @ (Bm.T @ Bb)
    # Axis normalise(a + B u): its derivative (I - a aᵀ) B / |a + B u|, in moved's plane coordinates.
    norm = float(np.linalg.norm(base.axis + Bb @ x[2:4]))
    D[:, :, 2:4] = D[:, :, 2:4] @ (Bm.T @ (np.eye(3) - np.outer(moved.axis, moved.axis)) @ Bb / norm)
    return D
