"""Two-frame rigid alignment: Levenberg-Marquardt on the error of Eq. 4 (paper §2.3), coarse to fine.

``align_pair`` returns ``M`` (4, 4) with ``X_t2 = R X_t1 + t``: it carries the object from its
pose at t1 to its pose at t2 (world coordinates, metres). Coarse to fine twice over: image pyramid
levels (half resolution per level) and CSP subsets (the coarse levels fit an evenly spread subset,
the finest level all CSPs), so most iterations run on cheap problems and the full problem only
polishes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from .csp_set import MIN_CSPS, usable_csps
from .error_model import DEFAULT_ALPHA, DEFAULT_TAU, ErrorOptions
from .frames import FrameImages
from .lm import LOSSES, LMSettings, levenberg_marquardt, robustify
from .two_way import TwoWayProblem
from .visibility import VISIBILITY

NUMERIC_STEP = 1e-4  # metres (0.1 mm, ~0.01 px): small against the motion, large against rounding


@dataclass(frozen=True)
class AlignOptions:
    """How ``align_pair`` fits a motion.

    alpha, tau: see ``ErrorOptions``. error: ``"full"`` (colour + silhouette, Eq. 1-2) or
    ``"silhouette"`` (Eq. 2 only). jacobian: ``"analytic"`` or ``"numeric"`` (forward differences).
    loss: robust loss (``LOSSES``) with scale ``f_scale`` in residual (colour) units, see
    ``lm.robustify``. levels: image pyramid levels, coarse to fine (1 = full resolution only).
    coarse_points: CSPs per frame (evenly spread) fitted at the coarse levels; 0 = all.
    max_iters: LM steps per solve. reweights: solves per level, each re-evaluating the held colour
    weights at the previous result; a level stops early once a solve moves the points less than
    ``step_tol`` metres (RMS scale; ``step_tol * 2**level`` at coarse levels). x_tol, f_tol: a
    solve stops once its step is shorter (metres) or would lower the cost by less than this
    fraction (``lm.LMSettings``).
    visibility: ``"transfer"`` or ``"source"``, see ``visibility.transfer_visibility``.
    min_csps: fewer usable CSPs in a frame raise ValueError naming it.
    keep_share: with an ``init`` given, it is returned unless the fit lowers the cost (at the
    finest level, each motion with its own colour weights) by at least this share of the cost
    at ``init``; 0: the fit always. A motion along a valley of nearly equal cost (a limb turned
    about its own length) then stays where it was instead of wandering.
    """

    alpha: float = DEFAULT_ALPHA
    tau: float = DEFAULT_TAU
    error: str = "full"
    jacobian: str = "analytic"
    loss: str = "cauchy"
    f_scale: float = 5.0
    levels: int = 2
    coarse_points: int = 500
    max_iters: int = 30
    reweights: int = 3
    step_tol: float = 2e-4
    x_tol: float = 1e-6
    f_tol: float = 1e-4
    visibility: str = "transfer"
    min_csps: int = MIN_CSPS
    keep_share: float = 0.0

    def __post_init__(self) -> None:
        for name, allowed in (
            ("error", ("full", "silhouette")),
            ("jacobian", ("analytic", "numeric")),
            ("loss", LOSSES),
            ("visibility", VISIBILITY),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, not {getattr(self, name)!r}")
        if self.levels < 1:
            raise ValueError(f"levels must be at least 1, not {self.levels}")

    @property
    def error_options(self) -> ErrorOptions:
        return ErrorOptions(self.alpha, self.tau, self.error == "full")


DEFAULT_ALIGN = AlignOptions()


@dataclass(frozen=True)
class SolveRecord:
    """One LM solve: pyramid level, solve index within it, CSPs used (t1, t2), how far it moved
    the points (metres, RMS scale), final cost, residual evaluations, whether a tolerance stopped it."""

    level: int
    solve: int
    n_csps: tuple[int, int]
    step: float
    cost: float
    n_evals: int
    converged: bool


@dataclass
class AlignInfo:
    """What happened in ``align_pair``.

    cost: final robust cost ``sum f² ρ(r²/f²)`` of Eq. 4's residuals at the finest level.
    initial_cost: the same at the start of the finest level (after the coarse levels).
    n_residuals: residuals of Eq. 4 at the finest level, those inside the silhouette (0) counted.
    rms: sqrt(cost / n_residuals). nfev: residual evaluations over all solves (each also forms J).
    solves: one ``SolveRecord`` per solve, coarsest first. seconds: wall time.
    n_csps: usable CSPs (t1, t2).
    """

    cost: float = 0.0
    initial_cost: float = 0.0
    rms: float = 0.0
    n_residuals: int = 0
    nfev: int = 0
    success: bool = True
    seconds: float = 0.0
    n_csps: tuple[int, int] = (0, 0)
    solves: list[SolveRecord] = field(default_factory=list)


def _objective(prob: TwoWayProblem, options: AlignOptions):
    """fun(p) -> robust (r, J) of ``prob``, J analytic or by forward differences."""

    def fun(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if options.jacobian == "analytic":
            lin = prob.evaluate(p, True)
            r, J = lin.r, lin.J
        else:
            r = prob.evaluate(p, False).r
            cols = [(prob.evaluate(p + e, False).r - r) / NUMERIC_STEP for e in np.eye(6) * NUMERIC_STEP]
            J = np.stack(cols, axis=1)
        r_rob, J_rob = robustify(r, J, options.loss, options.f_scale)
        assert J_rob is not None
        return r_rob, J_rob

    return fun


def cost_at(
    c1, frame1: FrameImages, c2, frame2: FrameImages, M: np.ndarray, options: AlignOptions
) -> tuple[float, int]:
    """The robust cost of Eq. 4 at motion M (4, 4), the colour weights held at M, of usable
    ``CSPSet`` c1, c2 in one pyramid level's images; and its residual count."""
    prob = TwoWayProblem(c1, frame1, c2, frame2, M, options.error_options, options.visibility)
    r, _ = robustify(prob.evaluate(np.zeros(6), False).r, None, options.loss, options.f_scale)
    return float(r @ r), prob.n_rows


def align_pair(
    csps1,
    frame1: FrameImages,
    csps2,
    frame2: FrameImages,
    init: np.ndarray | None = None,
    options: AlignOptions = DEFAULT_ALIGN,
) -> tuple[np.ndarray, AlignInfo]:
    """Rigid motion M (4, 4), ``X_t2 = M X_t1``, minimising Eq. 4, and an ``AlignInfo``.

    csps1, csps2: ``CSPSet`` (or anything with positions/colors/visible) of frames t1, t2.
    frame1, frame2: their ``FrameImages``. init: (4, 4) starting motion (identity if None).
    Raises ValueError naming the frame when it has fewer than ``options.min_csps`` usable CSPs.
    """
    # One BLAS thread: every product here is small ((m, 6)ᵀ (m, 6), (N, 3) (3, 3C)), and a threaded
    # OpenBLAS spins between them; on a busy 2-core machine JᵀJ took 10 ms instead of 0.6 ms.
    with threadpool_limits(limits=1, user_api="blas"):
        return _align_pair(csps1, frame1, csps2, frame2, init, options)


def _align_pair(
    csps1, frame1: FrameImages, csps2, frame2: FrameImages, init: np.ndarray | None, options: AlignOptions
) -> tuple[np.ndarray, AlignInfo]:
    t_start = time.perf_counter()
    c1 = usable_csps(csps1, len(frame1.cameras), frame1.label or "t1", options.min_csps)
    c2 = usable_csps(csps2, len(frame2.cameras), frame2.label or "t2", options.min_csps)
    M = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    info = AlignInfo(n_csps=(len(c1), len(c2)))
    pyr1, pyr2 = frame1.pyramid(options.levels), frame2.pyramid(options.levels)
    analytic = options.jacobian == "analytic"  # finite differences need a fixed row layout
    settings = LMSettings(max_iters=options.max_iters, x_tol=options.x_tol, f_tol=options.f_tol)
    for level in reversed(range(options.levels)):
        s1, s2 = (
            (c1, c2)
            if level == 0
            else (c1.spread_subset(options.coarse_points), c2.spread_subset(options.coarse_points))
        )
        for solve in range(max(1, options.reweights)):
            # Each solve holds the colour weights of its starting motion; re-solving from the result
            # re-selects them where the points now project (a fixed-point iteration).
            prob = TwoWayProblem(
                s1, pyr1[level], s2, pyr2[level], M, options.error_options, options.visibility, compact=analytic
            )
            res = levenberg_marquardt(_objective(prob, options), np.zeros(6), settings)
            M = prob.motion(res.x)
            if level == 0 and solve == 0:
                info.initial_cost = res.initial_cost
            info.nfev += res.n_evals
            step = float(np.linalg.norm(res.x))
            info.solves.append(
                SolveRecord(level, solve, (len(s1), len(s2)), step, res.cost, res.n_evals, res.converged)
            )
            # Coarse pixels are 2^level times larger, and the finer levels refine the result anyway.
            if step < options.step_tol * 2**level:
                break
    info.cost = res.cost
    info.n_residuals = prob.n_rows
    if options.keep_share > 0 and init is not None:
        start, rows = cost_at(c1, pyr1[0], c2, pyr2[0], np.asarray(init, dtype=np.float64), options)
        if cost_at(c1, pyr1[0], c2, pyr2[0], M, options)[0] > (1 - options.keep_share) * start:
            M, info.cost, info.n_residuals = np.asarray(init, dtype=np.float64).copy(), start, rows
    info.rms = float(np.sqrt(info.cost / max(1, info.n_residuals)))
    info.success = res.converged
    info.seconds = time.perf_counter() - t_start
    return M, info
