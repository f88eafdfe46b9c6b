"""True part of every CSP from per-pixel part-label images (the studio renders them), for evaluation."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinehull.geometry.camera import Camera

#: Offsets (dy, dx) tried in order, nearest first: a CSP's boundary pixel lies on the silhouette's
#: edge, so its projection can round to a background pixel just outside.
_OFFSETS = sorted(((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)), key=lambda o: o[0] ** 2 + o[1] ** 2)


def csp_true_labels(
    positions: np.ndarray, camera: np.ndarray, cameras: Sequence[Camera], labels: np.ndarray, background: int
) -> np.ndarray:
    """(N,) int: the label image's value at each CSP's boundary pixel in its source camera, -1 if none.

    positions (N, 3) metres; camera (N,) source camera index (-1: none); labels (C, H, W) part index
    per pixel, ``background`` off the object. A CSP lies on its source camera's ray through the
    boundary pixel, so projecting it there gives that pixel; the nearest labelled pixel of the 3x3
    around it is taken.
    """
    N = len(positions)
    C, H, W = labels.shape
    uv = np.zeros((N, 2))
    has = camera >= 0
    for j in range(C):  # one projection per camera, not per point
        sel = np.flatnonzero(camera == j)
        if len(sel):
            uv[sel] = cameras[j].project(positions[sel])
    cam = np.clip(camera, 0, C - 1)
    x0, y0 = np.rint(uv[:, 0]).astype(np.intp), np.rint(uv[:, 1]).astype(np.intp)
    out = np.full(N, -1, dtype=np.int64)
    for dy, dx in reversed(_OFFSETS):  # nearest last, so it overwrites
        x, y = np.clip(x0 + dx, 0, W - 1), np.clip(y0 + dy, 0, H - 1)
        v = labels[cam, y, x].astype(np.int64)
        out = np.where(has & (v != background), v, out)
    return out
