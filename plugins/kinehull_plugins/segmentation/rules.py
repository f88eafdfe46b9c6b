"""The paper's two clean-up rules after Eq. 7 (§3.1): spatial coherency (SCR) along the silhouette
contours and temporal consistency (TCR) between the motions to the previous and the next frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .classify import NEITHER


def contour_window(neighbours: np.ndarray, window: int) -> np.ndarray:
    """(N, 2 * window) int64: the rows of each point's ``window`` nearest neighbours on each side
    along its contour, nearest first (left ones, then right ones); -1 where there is none, and for
    a point already listed or the point itself (a contour shorter than the window wraps round).

    neighbours (N, 2) int: row of each point's left / right neighbour (``contour_neighbours``), -1
    for none.
    """
    nb = np.asarray(neighbours, dtype=np.int64)
    if window < 1:
        raise ValueError(f"the window must hold at least 1 neighbour a side, not {window}")
    n = len(nb)
    cols = []
    for side in (0, 1):
        at = np.arange(n)
        for _ in range(window):
            at = np.where(at >= 0, nb[np.maximum(at, 0), side], -1)
            cols.append(at)
    out = np.stack(cols, axis=1) if n else np.zeros((0, 2 * window), np.int64)
    seen = out == np.arange(n)[:, None]
    for j in range(1, out.shape[1]):
        seen[:, j] |= (out[:, :j] == out[:, j : j + 1]).any(axis=1)
    return np.where(seen, -1, out)


def spatial_coherency(labels: np.ndarray, neighbours: np.ndarray, agree: int = 2, window: int = 1) -> np.ndarray:
    """(N,) int16: ``labels`` (N,) where at least ``agree`` of a point's ``window`` nearest contour
    neighbours on each side (``contour_window``) carry the same label, else NEITHER.

    neighbours (N, 2) int: row of each point's left / right neighbour (``contour_neighbours``), -1
    for none. ``window`` 1, ``agree`` 2 is the paper's rule: both neighbours agree, and a point
    without both has nothing to confirm it. A wider window with ``agree`` below ``2 * window``
    tolerates ``2 * window - agree`` disagreeing neighbours: under silhouette noise Eq. 7 leaves
    scattered N labels along a contour, and the paper's rule turns each one into three.
    """
    lab = np.asarray(labels).astype(np.int16)
    nb = np.asarray(neighbours, dtype=np.int64)
    if nb.shape != (len(lab), 2):
        raise ValueError(f"neighbours are {nb.shape} for {len(lab)} labels, expected ({len(lab)}, 2)")
    if not 1 <= agree <= 2 * window:
        raise ValueError(f"agree must be 1 to {2 * window} neighbours (2 * window), not {agree}")
    around = contour_window(nb, window)
    same = ((around >= 0) & (lab[np.maximum(around, 0)] == lab[:, None])).sum(axis=1)
    return np.where(same >= agree, lab, NEITHER).astype(np.int16)


def temporal_consistency(directions: Sequence[np.ndarray]) -> np.ndarray:
    """(N,) int16: the label every direction agrees on, else NEITHER.

    directions: one or more (N,) labels of the same points, each from one motion (frame t_k to
    t_{k+1}, t_k to t_{k-1}); an end frame of a sequence has only one.
    """
    if not len(directions):
        raise ValueError("temporal consistency needs the labels of at least one direction")
    first = np.asarray(directions[0]).astype(np.int16)
    agree = np.ones(len(first), dtype=bool)
    for d in directions[1:]:
        d = np.asarray(d)
        if d.shape != first.shape:
            raise ValueError(f"labels of shapes {first.shape} and {d.shape} for the same points")
        agree &= d == first
    return np.where(agree, first, NEITHER).astype(np.int16)


def apply_rules(
    directions: Sequence[np.ndarray],
    neighbours: np.ndarray,
    spatial: bool = True,
    temporal: bool = True,
    agree: int = 2,
    window: int = 1,
) -> np.ndarray:
    """(N,) int16 labels of one frame's points from Eq. 7's labels of each direction (see
    ``temporal_consistency``): SCR on every direction (when ``spatial``), then TCR over them (when
    ``temporal``); without TCR the first direction's labels alone.

    neighbours (N, 2), agree and window as for ``spatial_coherency``.
    """
    if not len(directions):
        raise ValueError("apply_rules needs the labels of at least one direction")
    labs = [
        spatial_coherency(d, neighbours, agree, window) if spatial else np.asarray(d).astype(np.int16)
        for d in directions
    ]
    return temporal_consistency(labs) if temporal else labs[0]
