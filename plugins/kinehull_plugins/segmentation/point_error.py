"""Eq. 5-6: the colour + silhouette error of every CSP of one frame moved by a motion into another.

The aligner's error model (``FrameError``, ``point_costs``) does the work, with the colour weights
the aligner would use at that motion (``pair_weights``: transferred visibility, contour band
dropped), so a CSP's error here is its share of the aligner's (non-robust) cost.
"""

from __future__ import annotations

import numpy as np

from kinehull.geometry.rigid import apply, invert
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.error_model import DEFAULT_ERROR, ErrorOptions, FrameError, point_costs
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.visibility import pair_weights


def motion_point_errors(
    csps: CSPSet,
    source: FrameImages,
    target: FrameImages,
    M: np.ndarray,
    options: ErrorOptions = DEFAULT_ERROR,
    visibility: str = "transfer",
) -> np.ndarray:
    """(N,) float64 error ``E(W; M)`` of every CSP ``W`` of ``source`` moved by M (4, 4) into ``target``.

    Summed over the target's cameras: the squared silhouette distance (times alpha) in every camera,
    the squared colour difference in the cameras that see it (see ``aligner.error_model``). NaN for a
    CSP that is not usable (not finite, seen by no camera).
    """
    out = np.full(len(csps), np.nan)
    ok = np.flatnonzero(csps.usable())
    if not len(ok):
        return out
    c = csps.subset(ok)
    weights = pair_weights(c, source, target, M, options.tau, visibility)
    res = FrameError(target, c.colors, weights, options).residuals(apply(M, c.positions), gradient=False)
    out[ok] = point_costs(res, len(c))
    return out


def part_point_errors(
    csps: CSPSet,
    source: FrameImages,
    target: FrameImages,
    motions: np.ndarray,
    options: ErrorOptions = DEFAULT_ERROR,
    visibility: str = "transfer",
) -> np.ndarray:
    """(P, N) errors of the CSPs of ``source`` under each of P part motions (P, 4, 4) into ``target``:
    ``E_p(W) = E(W; M_p)`` of Eq. 5-6, the input of ``classify`` (Eq. 7)."""
    return np.stack([motion_point_errors(csps, source, target, M, options, visibility) for M in motions])


def sequence_point_errors(
    csps_per_frame: list[CSPSet],
    frames: list[FrameImages],
    poses: np.ndarray,
    options: ErrorOptions = DEFAULT_ERROR,
    partners: np.ndarray | None = None,
) -> list[np.ndarray]:
    """Per frame t, (N_t,) the median error of its CSPs under one motion over every other frame
    (every other of the frames ``partners`` where given).

    poses: (F, 4, 4), ``X_t = poses[t] X_ref``. Frame t's CSPs are moved into every frame s != t by
    ``poses[s] poses[t]^-1``. The median, not the mean, because a CSP of the rigid part still
    meets a few bad pairs (occluded by the moving limb, or turned into the contour band there), and
    one of them would decide a mean; pairs to every frame, not just the neighbours, because a limb
    moves further over longer gaps. On the studio's shoulder exercise (6 frames, 160x120) it put
    87% of the moving arm's CSPs above median + 2.5 MAD of the log error, against 77% for the mean
    over the neighbouring pairs (docs/segmentation.md). NaN where the CSP is not usable.
    """
    F = len(frames)
    if F < 2:
        raise ValueError("errors under a motion need at least two frames")
    out = []
    for t in range(F):
        errs = [
            motion_point_errors(csps_per_frame[t], frames[t], frames[s], poses[s] @ invert(poses[t]), options)
            for s in (range(F) if partners is None else partners)
            if s != t
        ]
        out.append(np.median(errs, axis=0))
    return out
