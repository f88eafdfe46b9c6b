"""Where along a hinge's axis line the joint is: an anchor from the two parts' surface points.

The motions fix a hinge only up to its axis line (solve.py); the parts' surface says where on the
line the joint is. Without a segmentation, a reference-frame CSP is given to the part whose motion
keeps it on the surface: moved into each other frame by that motion, it lands near that frame's CSPs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from kinehull.geometry.rigid import to_reference

#: How a part's points give the anchor: the midpoint of both parts' centroids, or one part's centroid.
ANCHOR_FROM = ("midpoint", "parent", "child")
#: Which of (parent, child) each way of ``ANCHOR_FROM`` takes its centroid(s) from.
ANCHOR_PARTS = {"midpoint": (0, 1), "parent": (0,), "child": (1,)}


def part_labels(
    reference: np.ndarray, frames: Sequence[np.ndarray], motions: np.ndarray, ref: int, tol_m: float
) -> np.ndarray:
    """Which of two parts each reference-frame point moves with.

    reference: (N, 3) points of frame ``ref``; frames: F arrays (N_t, 3) of each frame's points;
    motions: (2, F, 4, 4) ``X_t = M_t X_ref`` of the two parts. A point's score for a part is the
    median over the other frames of the distance from its moved position to the nearest point of
    that frame. Returns (N,) int8: 0 or 1, the part with the lower score when that score is under
    ``tol_m`` and the other's is not (points near the joint fit both and are left out), else -1.
    """
    others = [t for t in range(len(frames)) if t != ref and len(frames[t])]
    if not others or not len(reference):
        return np.full(len(reference), -1, dtype=np.int8)
    d = np.empty((2, len(others), len(reference)))
    for i, t in enumerate(others):
        tree = cKDTree(frames[t])
        for p in range(2):
            d[p, i] = tree.query(reference @ motions[p, t, :3, :3].T + motions[p, t, :3, 3])[0]
    score = np.median(d, axis=1)  # (2, N)
    fits = score < tol_m
    labels = np.full(len(reference), -1, dtype=np.int8)
    labels[fits[0] & ~fits[1]] = 0
    labels[fits[1] & ~fits[0]] = 1
    return labels


def labelled_points(
    frames: Sequence[np.ndarray], labels: Sequence[np.ndarray], motions: np.ndarray, part: int
) -> np.ndarray:
    """(K, 3) every frame's points labelled ``part``, carried back to the reference frame by that
    part's motion.

    frames: F arrays (N_t, 3); labels: F arrays (N_t,) of part indices (a segmentation's);
    motions: (P, F, 4, 4) ``X_t = M_t X_ref``, row ``part`` used.
    """
    return to_reference([X[lab == part] for X, lab in zip(frames, labels)], motions[part])


def csp_anchor(reference: np.ndarray, labels: np.ndarray, how: str = "midpoint") -> np.ndarray | None:
    """reference (N, 3), labels (N,) from :func:`part_labels` -> (3,) anchor, or None when a part
    it needs has no points. how: one of ``ANCHOR_FROM``."""
    if how not in ANCHOR_FROM:
        raise ValueError(f"anchor from {how!r}: expected one of {', '.join(ANCHOR_FROM)}")
    wanted = ANCHOR_PARTS[how]
    if any(not (labels == p).any() for p in wanted):
        return None
    return np.mean([reference[labels == p].mean(axis=0) for p in wanted], axis=0)


def centre_on_axis(
    centre: np.ndarray, axis: np.ndarray, points: np.ndarray, radius: float, span: float = 0.1, min_points: int = 8
) -> np.ndarray:
    """(3,) the point of a hinge's axis line (``centre`` (3,), unit ``axis`` (3,)) midway between
    where the line leaves the limb: the surface ``points`` (N, 3) within ``radius`` of the line and
    ``span`` of ``centre`` are the two patches it pierces, and the middle of their extent along the
    axis (5th to 95th percentile) is the joint. ``centre`` unchanged with fewer than ``min_points``.

    The joint fit fixes a hinge only up to its line; the child-centroid anchor lands about a
    centimetre off along it at the studio's elbows, this within about one millimetre."""
    d = points - centre
    along = d @ axis
    perp = np.linalg.norm(d - along[:, None] * axis, axis=1)
    near = (perp <= radius) & (np.abs(along) <= span)
    if near.sum() < min_points:
        return centre
    lo, hi = np.percentile(along[near], [5, 95])
    return centre + axis * (lo + hi) / 2
