"""A small Levenberg-Marquardt loop on normal equations, and robust losses as residual rescaling.

For a handful of parameters and tens of thousands of residuals the work is in the residual model;
the solver only needs ``JᵀJ`` (6 x 6) and ``Jᵀr``. A hand loop evaluates r and J together once per
trial step (scipy's MINPACK wrapper asked for them separately and did a QR of the whole J).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")


def robustify(r: np.ndarray, J: np.ndarray | None, loss: str, f_scale: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Rescale residuals so that ``sum(r_new**2) = sum(f² ρ(r²/f²))`` (scipy's loss definitions).

    r: (m,), J: (m, n) or None. ``r_new = sign(r) f sqrt(ρ(z))``, ``z = (r / f)²``, with the exact
    derivative applied to J's rows. Gauss-Newton / LM on ``r_new`` then minimises the robust cost
    itself; the mapping is smooth with slope 1 at r = 0.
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
        raise ValueError(f"loss must be one of {LOSSES}, not {loss!r}")
    s = np.sqrt(rho)
    r_new = np.sign(r) * f_scale * s
    if J is None:
        return r_new, None
    # d r_new / d r = ρ'(z) |r| / (f sqrt ρ(z)) -> 1 as r -> 0.
    small = z < 1e-12
    slope = np.where(small, 1.0, drho * np.abs(r) / (f_scale * np.where(small, 1.0, s)))
    return r_new, J * slope[:, None]


@dataclass(frozen=True)
class LMSettings:
    """max_iters: accepted-or-rejected steps at most. x_tol: stop once a step is shorter (parameter
    units). f_tol: stop once a step lowers the cost by less than this fraction. lambda0: initial
    damping, relative to diag(JᵀJ)."""

    max_iters: int = 30
    x_tol: float = 1e-6
    f_tol: float = 1e-5
    lambda0: float = 1e-3


@dataclass(frozen=True)
class LMResult:
    """x: (n,) solution. cost: sum r² at x. initial_cost: at x0. n_evals: calls of ``fun``.
    converged: a tolerance was met (False: max_iters or no descent step found)."""

    x: np.ndarray
    cost: float
    initial_cost: float
    n_evals: int
    converged: bool


def levenberg_marquardt(
    fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], x0: np.ndarray, settings: LMSettings = LMSettings()
) -> LMResult:
    """Minimise ``sum(r(x)**2)``; ``fun(x)`` returns r (m,) and J (m, n) at x
    (``levenberg_marquardt_normal`` on ``(r·r, JᵀJ, Jᵀr)``)."""

    def normal(x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        r, J = fun(x)
        return float(r @ r), J.T @ J, J.T @ r

    return levenberg_marquardt_normal(normal, x0, settings)


Normal = Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]]  # x -> cost, JᵀJ, Jᵀr


def levenberg_marquardt_normal(fun: Normal, x0: np.ndarray, settings: LMSettings = LMSettings()) -> LMResult:
    """Minimise a least-squares cost given its normal equations: ``fun(x)`` returns the cost
    ``sum r²``, ``JᵀJ`` (n, n) and ``Jᵀr`` (n,) at x (a caller that accumulates them never forms J).

    Marquardt damping ``(JᵀJ + λ diag JᵀJ) δ = -Jᵀr`` with Nielsen's update of λ from the ratio of
    actual to predicted decrease. Stops when a step is shorter than ``x_tol`` or the decrease that
    the linear model predicts for it is under ``f_tol`` of the cost: then no step is worth its
    evaluation (the point of the test: without it the tail is a string of rejected, ever shorter steps).
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    cost, A, g = fun(x)
    initial = cost
    n_evals, lam, nu, converged = 1, settings.lambda0, 2.0, False
    for _ in range(settings.max_iters):
        d = np.diag(A)
        try:
            step = np.linalg.solve(A + lam * np.diag(np.maximum(d, 1e-12 * max(d.max(), 1e-300))), -g)
        except np.linalg.LinAlgError:
            break
        predicted = -(2 * g @ step + step @ A @ step)
        if predicted <= settings.f_tol * cost or np.linalg.norm(step) < settings.x_tol:
            converged = True
            break
        new, A_new, g_new = fun(x + step)
        n_evals += 1
        rho = (cost - new) / predicted
        if rho > 0:
            x, cost, A, g = x + step, new, A_new, g_new
            lam *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
            nu = 2.0
        else:
            lam *= nu
            nu *= 2
            if lam > 1e10:
                break
    return LMResult(x, cost, initial, n_evals, converged)
