"""The exact Euclidean distance transform of a mask, compiled (numba, cached).

Felzenszwalb & Huttenlocher's two passes ("Distance Transforms of Sampled Functions", 2012): per
column the distance to the nearest mask pixel in that column, then per row the lower envelope of
the parabolas ``(x - x')² + g(x')²``. In integers, so the squared distances are exact and the
roots the same every call. Only the columns that hold a mask pixel enter a row's envelope (a
subject fills a fifth of a studio image's columns or less), which with one thread is about twice
as fast as OpenCV's exact transform (tested equal, bit for bit: ``silhouette_distance_reference``
in tests/test_inside_distance.py).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy")
def mask_distance(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool -> (H, W) float32 distance in pixels from each pixel to the nearest True pixel
    (0 on it; inf everywhere without one)."""
    H, W = mask.shape
    cols = np.empty(W, np.int64)  # the columns holding a mask pixel
    n = 0
    for x in range(W):
        for y in range(H):
            if mask[y, x]:
                cols[n] = x
                n += 1
                break
    out = np.empty((H, W), np.float32)
    if n == 0:
        out[:] = np.inf
        return out
    g = np.empty((H, n), np.int64)  # vertical distance to the column's nearest mask pixel
    far = H + W  # more than any distance within the image: a column's pixel beyond all of its own
    for j in range(n):
        x, last = cols[j], -1
        for y in range(H):
            if mask[y, x]:
                last = y
            g[y, j] = y - last if last >= 0 else far
        last = -1
        for y in range(H - 1, -1, -1):
            if mask[y, x]:
                last = y
            if last >= 0 and last - y < g[y, j]:
                g[y, j] = last - y
    v = np.empty(n, np.int64)  # the envelope's parabolas (indices into cols) ...
    z = np.empty(n + 1)  # ... and where each one starts
    for y in range(H):
        k = 0
        v[0], z[0], z[1] = 0, -np.inf, np.inf
        for q in range(1, n):
            fq = g[y, q] * g[y, q] + cols[q] * cols[q]
            while True:
                p = v[k]
                s = (fq - g[y, p] * g[y, p] - cols[p] * cols[p]) / (2.0 * (cols[q] - cols[p]))
                if s > z[k]:
                    k += 1
                    v[k], z[k], z[k + 1] = q, s, np.inf
                    break
                if k == 0:
                    v[0] = q
                    break
                k -= 1
        k = 0
        for x in range(W):
            while z[k + 1] < x:
                k += 1
            p = v[k]
            dx = x - cols[p]
            out[y, x] = np.sqrt(np.float32(dx * dx + g[y, p] * g[y, p]))
    return out
