"""Two-frame rigid alignment by Levenberg-Marquardt on the error of Eq. 4 (paper §2.3).

``align_pair`` returns ``M`` (4, 4) with ``X_t2 = R X_t1 + t``: it carries the object from its
pose at t1 to its pose at t2 (world coordinates, metres).

Parameterisation: ``M(p) = Δ(p) · M0`` where ``M0`` is the current estimate (``init`` at the
start of each pyramid level) and ``Δ(p) X = R(ω) (X - c) + c + τ`` rotates about ``c``, the centroid
of the CSPs in t2 coordinates. Rotating about the centroid rather than the world origin decouples
rotation from translation (the origin may be metres away), and ``p = (ρ ω, τ)``, with ``ρ`` the RMS
radius of the CSPs, puts both halves in metres so the problem is well scaled.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import apply

from .error import (
    MIN_CSPS,
    CSPSet,
    ErrorOptions,
    FrameImages,
    as_csps,
    pair_weights,
    residuals,
    rotvec_jacobian,
    skew,
)


@dataclass
class AlignInfo:
    """What happened in ``align_pair``.

    cost: final robust cost ``sum f² ρ(r²/f²)`` of Eq. 4's residuals at the finest level.
    initial_cost: E at the start of the finest level (after the coarse levels). rms: sqrt(cost / n_residuals).
    nfev, njev: residual and Jacobian evaluations over all levels. levels: one dict per level run,
    coarsest first (level, solve, cost, nfev, status). seconds: wall time. n_csps: (used at t1, used at t2).
    """

    cost: float = 0.0
    initial_cost: float = 0.0
    rms: float = 0.0
    n_residuals: int = 0
    nfev: int = 0
    njev: int = 0
    success: bool = True
    message: str = ""
    seconds: float = 0.0
    n_csps: tuple[int, int] = (0, 0)
    levels: list[dict] = field(default_factory=list)


LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")


class _Problem:
    """Residual and Jacobian of Eq. 4 in the local parameters ``p`` around ``M0``."""

    def __init__(self, c1: CSPSet, f1: FrameImages, c2: CSPSet, f2: FrameImages, M0, opts, visibility):
        self.c1, self.f1, self.c2, self.f2, self.opts = c1, f1, c2, f2, opts
        self.M0 = M0
        self.R0T = M0[:3, :3].T
        self.t0 = M0[:3, 3]
        self.Y0 = apply(M0, c1.positions)  # t1 CSPs in t2 coordinates under M0
        self.c = np.concatenate([self.Y0, c2.positions]).mean(axis=0)
        self.rho = float(np.sqrt(((np.concatenate([self.Y0, c2.positions]) - self.c) ** 2).sum(1).mean())) or 1.0
        # Colour weights are fixed for the whole solve: weights that followed p would make r jump
        # (visibility) or reward sliding points into the contour band (inside weight).
        self.v1 = pair_weights(c1, f1, f2, M0, opts, visibility)
        self.v2 = pair_weights(c2, f2, f1, np.linalg.inv(M0), opts, visibility)

    def motion(self, p: np.ndarray) -> np.ndarray:
        """(4, 4) M(p) = Δ(p) M0."""
        R = Rotation.from_rotvec(p[:3] / self.rho).as_matrix()
        D = np.eye(4)
        D[:3, :3] = R
        D[:3, 3] = self.c + p[3:] - R @ self.c
        return D @ self.M0

    def _points(self, p: np.ndarray, jac: bool):
        w = p[:3] / self.rho
        R = Rotation.from_rotvec(w).as_matrix()
        tau = p[3:]
        a = self.Y0 - self.c
        Y = a @ R.T + self.c + tau  # forward: Δ M0 X1
        b = self.c2.positions - self.c - tau
        Zp = b @ R + self.c  # Δ⁻¹ X2, Rᵀ applied to each row
        Z = (Zp - self.t0) @ self.R0T.T  # M0⁻¹ Δ⁻¹ X2
        if not jac:
            return Y, Z, None, None
        Jr = rotvec_jacobian(w) / self.rho
        dY = np.empty((len(Y), 3, 6))
        dY[:, :, :3] = -R @ skew(a) @ Jr
        dY[:, :, 3:] = np.eye(3)
        # d(R(-w) b)/dw = R(-w) [b]x J_r(-w); d/dτ = -Rᵀ
        dZ = np.empty((len(Z), 3, 6))
        dZ[:, :, :3] = R.T @ skew(b) @ (rotvec_jacobian(-w) / self.rho)
        dZ[:, :, 3:] = -R.T
        dZ = self.R0T @ dZ
        return Y, Z, dY, dZ

    def raw(self, p: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual of Eq. 4 at p (forward terms, then backward) and its (m, 6) Jacobian if ``jac``."""
        Y, Z, dY, dZ = self._points(p, jac)
        r1, J1 = residuals(Y, self.c1.colors, self.v1, self.f2, self.opts, dY)
        r2, J2 = residuals(Z, self.c2.colors, self.v2, self.f1, self.opts, dZ)
        return np.concatenate([r1, r2]), (np.concatenate([J1, J2]) if jac else None)


def robustify(r: np.ndarray, J: np.ndarray | None, loss: str, f_scale: float):
    """Rescale residuals so that ``sum(r_new**2) = sum(f² ρ(r²/f²))`` (scipy's loss definitions).

    ``r_new = sign(r) f sqrt(ρ(z))``, ``z = (r / f)²``, with the exact derivative applied to J's rows.
    Gauss-Newton / LM on ``r_new`` then minimises the robust cost itself, so MINPACK's LM (which
    takes no loss) can be used; the mapping is smooth with slope 1 at r = 0.
    """
    if loss == "linear":
        return r, J
    z = (r / f_scale) ** 2
    if loss == "huber":
        rho, drho = np.where(z <= 1, z, 2 * np.sqrt(z) - 1), np.where(z <= 1, 1.0, 1 / np.sqrt(np.maximum(z, 1)))
    elif loss == "soft_l1":
        rho, drho = 2 * (np.sqrt(1 + z) - 1), 1 / np.sqrt(1 + z)
    elif loss == "cauchy":
        rho, drho = np.log1p(z), 1 / (1 + z)
    elif loss == "arctan":
        rho, drho = np.arctan(z), 1 / (1 + z * z)
    else:
        raise ValueError(f"loss must be linear, huber, soft_l1, cauchy or arctan, not {loss!r}")
    s = np.sqrt(rho)
    r_new = np.sign(r) * f_scale * s
    if J is None:
        return r_new, None
    # d r_new / d r = ρ'(z) |r| / (f sqrt ρ(z)) -> 1 as r -> 0.
    small = z < 1e-12
    slope = np.where(small, 1.0, drho * np.abs(r) / (f_scale * np.where(small, 1.0, s)))
    return r_new, J * slope[:, None]


class _Objective:
    """fun/jac pair for least_squares; fun also forms J and caches it, since LM asks for J at the
    point fun just evaluated and both need the same projections and image samples."""

    def __init__(self, prob: _Problem, loss: str, f_scale: float, analytic: bool):
        self.prob, self.loss, self.f_scale, self.analytic = prob, loss, f_scale, analytic
        self._key: bytes | None = None
        self._J: np.ndarray | None = None

    def fun(self, p: np.ndarray) -> np.ndarray:
        r, J = robustify(*self.prob.raw(p, self.analytic), self.loss, self.f_scale)
        self._key, self._J = p.tobytes(), J
        return r

    def jac(self, p: np.ndarray) -> np.ndarray:
        if self._key != p.tobytes():
            self.fun(p)
        return self._J


def _checked(csps, frame: FrameImages, which: str, min_csps: int) -> CSPSet:
    c = as_csps(csps)
    C = len(frame.cameras)
    if c.visible.shape[1] != C:
        raise ValueError(
            f"frame {frame.label or which}: CSP visibility has {c.visible.shape[1]} cameras, frame has {C}"
        )
    ok = c.usable()
    if ok.sum() < min_csps:
        raise ValueError(
            f"frame {frame.label or which}: only {int(ok.sum())} usable CSPs (finite and seen by a camera) "
            f"of {len(c)}; alignment needs at least {min_csps}"
        )
    return c.subset(ok)


def align_pair(
    csps1,
    frame1: FrameImages,
    csps2,
    frame2: FrameImages,
    init: np.ndarray | None = None,
    alpha: float = ErrorOptions.alpha,
    tau: float = ErrorOptions.tau,
    error: str = "full",
    jacobian: str = "analytic",
    loss: str = "cauchy",
    f_scale: float = 5.0,
    levels: int = 2,
    max_iters: int = 30,
    visibility: str = "transfer",
    reweights: int = 3,
    step_tol: float = 2e-4,
    method: str = "lm",
    min_csps: int = MIN_CSPS,
) -> tuple[np.ndarray, AlignInfo]:
    """Rigid motion M (4, 4), ``X_t2 = M X_t1``, minimising Eq. 4, and an ``AlignInfo``.

    csps1, csps2: ``CSPSet`` (or anything with positions/colors/visible) of frames t1, t2.
    frame1, frame2: their ``FrameImages``. init: (4, 4) starting motion (identity if None).
    alpha, tau: see ``ErrorOptions``. error: ``"full"`` (colour + silhouette, Eq. 1-2) or
    ``"silhouette"`` (Eq. 2 only). jacobian: ``"analytic"`` (image and projection derivatives) or
    ``"numeric"`` (scipy 2-point differences). loss: scipy robust loss (``"linear"``, ``"huber"``,
    ``"soft_l1"``, ``"cauchy"``, ``"arctan"``) with scale ``f_scale`` in residual units (colour
    units), applied by ``robustify`` so that MINPACK LM can run it. levels: pyramid levels,
    coarse to fine (1 = full resolution only). max_iters: LM iterations per solve. reweights: solves
    per level, each re-evaluating the colour weights at the previous result; stops early once a
    solve moves the points less than ``step_tol`` metres (RMS scale). method: ``"lm"`` (MINPACK
    Levenberg-Marquardt) or ``"trf"`` (scipy's trust-region reflective, for comparison).
    visibility: ``"transfer"`` or ``"source"``, see ``transfer_visibility``.
    Raises ValueError naming the frame when it has fewer than ``min_csps`` usable CSPs.
    """
    t_start = time.perf_counter()
    if error not in ("full", "silhouette"):
        raise ValueError(f"error must be 'full' or 'silhouette', not {error!r}")
    if jacobian not in ("analytic", "numeric"):
        raise ValueError(f"jacobian must be 'analytic' or 'numeric', not {jacobian!r}")
    if visibility not in ("transfer", "source"):
        raise ValueError(f"visibility must be 'transfer' or 'source', not {visibility!r}")
    c1 = _checked(csps1, frame1, "t1", min_csps)
    c2 = _checked(csps2, frame2, "t2", min_csps)
    opts = ErrorOptions(alpha=alpha, tau=tau, use_color=(error == "full"))
    M = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    info = AlignInfo(n_csps=(len(c1), len(c2)))
    pyr1, pyr2 = frame1.pyramid(levels), frame2.pyramid(levels)
    if method not in ("lm", "trf"):
        raise ValueError(f"method must be 'lm' or 'trf', not {method!r}")
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}, not {loss!r}")
    if jacobian == "analytic":
        # MINPACK counts max_nfev as residual calls; an LM iteration is ~1-2 of them.
        kw: dict = {"max_nfev": 3 * max_iters}
    else:
        # Steps of 1e-4 (0.1 mm, ~0.01 px): small against the motion, large against float rounding.
        kw = {"jac": "2-point", "diff_step": 1e-4, "max_nfev": 3 * max_iters * 7}
    for level in reversed(range(levels)):
        for outer in range(max(1, reweights)):
            # Each solve holds the colour weights of its starting motion; re-solving from the result
            # re-selects them where the points now project (a fixed-point iteration).
            prob = _Problem(c1, pyr1[level], c2, pyr2[level], M, opts, visibility)
            obj = _Objective(prob, loss, f_scale, jacobian == "analytic")
            p0 = np.zeros(6)
            if level == 0 and outer == 0:
                r0 = obj.fun(p0)
                info.initial_cost = float(r0 @ r0)
            res = least_squares(obj.fun, p0, **{"jac": obj.jac, **kw}, method=method, x_scale=1.0)
            M = prob.motion(res.x)
            info.nfev += int(res.nfev)
            info.njev += int(res.njev or 0)
            cost = float(res.fun @ res.fun)
            info.levels.append(
                {"level": level, "solve": outer, "cost": cost, "nfev": int(res.nfev), "status": res.status}
            )
            if np.linalg.norm(res.x) < step_tol:
                break
    info.cost = cost
    info.n_residuals = len(res.fun)
    info.rms = float(np.sqrt(cost / max(1, len(res.fun))))
    info.success = bool(res.status > 0)
    info.message = str(res.message)
    info.seconds = time.perf_counter() - t_start
    return M, info
