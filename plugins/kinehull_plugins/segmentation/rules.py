"""The paper's two clean-up rules after Eq. 7 (§3.1): spatial coherency (SCR) along the silhouette
contours and temporal consistency (TCR) between the motions to the previous and the next frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .classify import NEITHER


def spatial_coherency(labels: np.ndarray, neighbours: np.ndarray, agree: int = 2) -> np.ndarray:
    """(N,) int16: ``labels`` (N,) where at least ``agree`` (1 or 2) of a point's left and right
    contour neighbours carry the same label, else NEITHER.

    neighbours (N, 2) int: row of each point's left / right neighbour (``contour_neighbours``), -1
    for none. With ``agree`` 2 (the paper's rule) a point without both neighbours has nothing to
    confirm it and becomes NEITHER too.
    """
    lab = np.asarray(labels).astype(np.int16)
    nb = np.asarray(neighbours, dtype=np.int64)
    if nb.shape != (len(lab), 2):
        raise ValueError(f"neighbours are {nb.shape} for {len(lab)} labels, expected ({len(lab)}, 2)")
    if agree not in (1, 2):
        raise ValueError(f"agree must be 1 or 2 neighbours, not {agree}")
    around = lab[np.where(nb >= 0, nb, 0)]
    same = ((nb >= 0) & (around == lab[:, None])).sum(axis=1)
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
) -> np.ndarray:
    """(N,) int16 labels of one frame's points from Eq. 7's labels of each direction (see
    ``temporal_consistency``): SCR on every direction (when ``spatial``), then TCR over them (when
    ``temporal``); without TCR the first direction's labels alone.

    neighbours (N, 2) and agree as for ``spatial_coherency``.
    """
    if not len(directions):
        raise ValueError("apply_rules needs the labels of at least one direction")
    labs = [spatial_coherency(d, neighbours, agree) if spatial else np.asarray(d).astype(np.int16) for d in directions]
    return temporal_consistency(labs) if temporal else labs[0]
