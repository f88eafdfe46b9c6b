"""Eq. 7 for P parts: each point goes to the part of least error if it wins clearly, else to none."""

from __future__ import annotations

import numpy as np

#: Label of a point that no part wins (N in the paper); the same value as the artifact's NEITHER.
NEITHER = -1
RULES = ("margin", "ratio")


def classify(errors: np.ndarray, tau: float, rule: str = "margin") -> np.ndarray:
    """(N,) int16 part labels from errors (P, N): the error of every point under every part's motion.

    rule ``"margin"`` (Eq. 7): point n goes to the part ``p`` of least error if
    ``E_p < E_second - tau``; ``"ratio"``: if ``E_p < tau * E_second`` (0 < tau < 1, scale-free).
    Otherwise, and where any of its errors is not finite, it is ``NEITHER``. With one part, every
    point of finite error is that part's.
    """
    E = np.asarray(errors, dtype=np.float64)
    if E.ndim != 2 or E.shape[0] < 1:
        raise ValueError(f"errors must be (P, N) with P >= 1, got {E.shape}")
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, not {rule!r}")
    if rule == "ratio" and not 0 < tau < 1:
        raise ValueError(f"the ratio rule needs 0 < tau < 1, got {tau}")
    ok = np.isfinite(E).all(0)
    if E.shape[0] == 1:
        return np.where(ok, 0, NEITHER).astype(np.int16)
    two = np.partition(np.where(ok, E, 0.0), 1, axis=0)[:2]  # least and second least error
    best = np.argmin(np.where(ok, E, 0.0), axis=0)
    wins = two[0] < two[1] - tau if rule == "margin" else two[0] < tau * two[1]
    return np.where(ok & wins, best, NEITHER).astype(np.int16)
