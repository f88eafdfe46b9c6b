"""Dominant-motion initialisation (paper §3.2): split CSPs by their error under the motion of the whole.

When one part is much larger than the other (the body against one limb), the motion fitted to all
CSPs is the large part's: its CSPs have a small error under it, the other part's a large one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .classify import NEITHER

DOMINANT, OTHER = 0, 1
MAD_SCALE = 1.4826  # MAD -> standard deviation of a normal distribution
METHODS = ("mad", "quantile")


class UnimodalError(ValueError):
    """The errors hold no second group: nothing moves differently from the dominant motion."""


@dataclass(frozen=True)
class Thresholds:
    """Errors at or below ``dominant`` go to the dominant part, at or above ``other`` to the other,
    those between to neither (same units as the errors)."""

    dominant: float
    other: float


def error_thresholds(
    errors: np.ndarray, method: str = "mad", k_dominant: float = 2.0, k_other: float = 3.0
) -> Thresholds:
    """Thresholds for errors (N,) (finite values are used; NaN are ignored).

    ``"mad"`` (default): on ``l = log10(1 + E)``, whose bulk (the dominant part) is roughly normal,
    ``median(l) + k * 1.4826 * MAD(l)`` with ``k = k_dominant`` and ``k_other``. The log because
    errors of the dominant part spread over decades (colour noise at 1, a contour pixel at 100s);
    median and MAD because the other part is a minority tail that must not move them.
    ``"quantile"``: ``k_dominant`` and ``k_other`` are quantiles of E in [0, 1] instead.
    """
    e = np.asarray(errors, dtype=np.float64)
    e = e[np.isfinite(e)]
    if not len(e):
        raise ValueError("no finite errors to threshold")
    if not k_dominant <= k_other:
        raise ValueError(f"k_dominant ({k_dominant}) must not exceed k_other ({k_other})")
    if method == "quantile":
        if not 0 <= k_dominant <= k_other <= 1:
            raise ValueError(f"quantiles must lie in [0, 1], got {k_dominant}, {k_other}")
        lo, hi = np.quantile(e, [k_dominant, k_other])
        return Thresholds(float(lo), float(hi))
    if method != "mad":
        raise ValueError(f"method must be one of {METHODS}, not {method!r}")
    lg = np.log10(1.0 + np.maximum(e, 0.0))
    med = float(np.median(lg))
    s = MAD_SCALE * float(np.median(np.abs(lg - med)))
    if s == 0:
        raise UnimodalError("the errors under the dominant motion have no spread (MAD 0): nothing to split")
    return Thresholds(float(10 ** (med + k_dominant * s) - 1), float(10 ** (med + k_other * s) - 1))


def split_by_error(errors: np.ndarray, thresholds: Thresholds) -> np.ndarray:
    """(N,) int16 labels: DOMINANT at or below ``thresholds.dominant``, OTHER at or above
    ``thresholds.other``, NEITHER between them or where the error is not finite."""
    e = np.asarray(errors, dtype=np.float64)
    lab = np.full(e.shape, NEITHER, dtype=np.int16)
    fin = np.isfinite(e)
    lab[fin & (e <= thresholds.dominant)] = DOMINANT
    lab[fin & (e >= thresholds.other) & (e > thresholds.dominant)] = OTHER
    return lab


def dominant_split(
    errors_per_frame: list[np.ndarray],
    method: str = "mad",
    k_dominant: float = 2.0,
    k_other: float = 3.0,
    min_other_share: float = 0.02,
) -> tuple[list[np.ndarray], Thresholds]:
    """Per frame (N_t,) int16 labels (DOMINANT, OTHER, NEITHER) from the errors of every frame's
    CSPs under the dominant motion, thresholded together (``error_thresholds``).

    Raises ``UnimodalError`` when fewer than ``min_other_share`` of the finite errors reach the
    ``other`` threshold: nothing moves differently from the dominant motion.
    """
    every = np.concatenate([np.asarray(e, dtype=np.float64) for e in errors_per_frame])
    th = error_thresholds(every, method, k_dominant, k_other)
    labels = [split_by_error(e, th) for e in errors_per_frame]
    n_fin = int(np.isfinite(every).sum())
    n_other = sum(int((lab == OTHER).sum()) for lab in labels)
    if n_other < min_other_share * n_fin:
        raise UnimodalError(
            f"only {n_other} of {n_fin} CSPs ({n_other / max(n_fin, 1):.1%}) have an error of {th.other:.4g} or more "
            f"under the dominant motion (less than min_other_share {min_other_share:.0%}): nothing seems to move "
            "differently from the whole; is one part really moving against the rest?"
        )
    return labels, th


def typical_outside_px(errors_per_frame: list[np.ndarray], alpha: float, n_cameras: int) -> float:
    """The median CSP's silhouette error (Eq. 2: ``alpha`` times the sum over ``n_cameras`` cameras
    of its squared distance outside each silhouette, in pixels) as that distance, RMS over the
    cameras; NaN without a finite error.

    Where the dominant motion fits, most CSPs land inside every silhouette and this is 0 or a
    fraction of a pixel; tens of pixels mean the motion itself did not fit.
    """
    every = np.concatenate([np.asarray(e, dtype=np.float64) for e in errors_per_frame])
    every = every[np.isfinite(every)]
    if not len(every):
        return float("nan")
    return float(np.sqrt(max(float(np.median(every)), 0.0) / (alpha * n_cameras)))
