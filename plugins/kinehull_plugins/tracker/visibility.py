"""Which cameras see a model point at a given pose, without rendering (no z-buffer).

Rule: camera j sees point X with outward normal n when ``n . (C_j - X) / |C_j - X| > cos(max_angle)``
(the point faces the camera: the rigid aligner's transferred visibility, ``aligner.visibility``,
with the normal carried by the model instead of guessed from source cameras), and, optionally,
the segment from X to the camera passes through no other part's capsule (``part_capsules``:
another part in front, e.g. an arm before the chest). docs/tracking.md measures both against the
studio's rendered depth: facing alone keeps 31-40% hidden pairs, with the capsules 13-15%.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import kernels

DEFAULT_FACING_DEG = 75.0  # grazing views hold mixed colours; beyond this a pair's colour term is dropped


def facing_cameras(
    points: np.ndarray, normals: np.ndarray, centres: np.ndarray, max_angle_deg: float = DEFAULT_FACING_DEG
) -> np.ndarray:
    """points, normals: (N, 3) world; centres: (C, 3) camera centres -> (N, C) bool."""
    d = centres[None] - points[:, None]  # (N, C, 3)
    cos = np.einsum("nck,nk->nc", d, normals) / np.maximum(np.linalg.norm(d, axis=2), 1e-12)
    return cos > np.cos(np.radians(max_angle_deg))


def part_capsules(points: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A capsule around each part's points (part frames): ends (P, 2, 3) and radius (P,).

    The axis is the points' principal direction; the ends are the extreme projections on it pulled
    in by the radius; the radius is the median distance from the axis (a capsule inside the part
    more than around it: an occluder drawn too large hides visible points).
    """
    ends, radii = [], []
    for x in points:
        c = x.mean(axis=0)
        _, _, vt = np.linalg.svd(x - c, full_matrices=False)
        d = vt[0]
        s = (x - c) @ d
        r = float(np.median(np.linalg.norm((x - c) - np.outer(s, d), axis=1)))
        lo, hi = s.min() + r, s.max() - r
        if lo > hi:
            lo = hi = 0.5 * (s.min() + s.max())
        ends.append([c + lo * d, c + hi * d])
        radii.append(r)
    return np.array(ends), np.array(radii)


def hidden_by_parts(
    points: np.ndarray, part: np.ndarray, cameras: np.ndarray, ends: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """(K,) bool for K (point, camera) pairs: the segment from the point (K, 3) of part ``part``
    (K,) to the camera centre (K, 3) passes through the capsule (world ends (P, 2, 3), radii (P,))
    of another part.

    No z-buffer: a closed-form segment-to-segment distance per (pair, capsule), K x P of them, in a
    compiled loop (``kernels.hidden_by_parts``; ``hidden_by_parts_reference`` is its numpy form).
    """
    f = np.ascontiguousarray
    return kernels.hidden_by_parts(
        f(points, np.float64), f(part, np.intp), f(cameras, np.float64), f(ends, np.float64), f(radii, np.float64)
    )


def hidden_by_parts_reference(
    points: np.ndarray, part: np.ndarray, cameras: np.ndarray, ends: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """``hidden_by_parts`` in numpy, (K, P) arrays at a time: the reference the tests compare with."""
    p0 = points[:, None, :]  # the ray from the point ...
    u = cameras[:, None, :] - p0  # ... to the camera, (K, 1, 3)
    q0 = ends[None, :, 0]  # capsule axes, (1, P, 3)
    v = ends[None, :, 1] - q0
    w = p0 - q0
    a, b, c = (u * u).sum(-1), (u * v).sum(-1), (v * v).sum(-1)  # (K, P)
    d, e = (u * w).sum(-1), (v * w).sum(-1)
    den = a * c - b * b
    s = np.clip(np.divide(b * e - c * d, den, out=np.zeros_like(den), where=den > 1e-12), 0.0, 1.0)
    t = np.divide(b * s + e, c, out=np.zeros_like(den), where=c > 1e-12)
    t_c = np.clip(t, 0.0, 1.0)
    s_c = np.clip(np.divide(b * t_c - d, a, out=np.zeros_like(den), where=a > 1e-12), 0.0, 1.0)
    s = np.where(t != t_c, s_c, s)  # the nearest point on the axis is an end: re-project onto the ray
    gap = w + s[..., None] * u - t_c[..., None] * v
    hit = (gap * gap).sum(-1) < radii**2
    hit[np.arange(len(points)), part] = False  # a part does not hide itself (the facing rule covers that)
    return hit.any(axis=1)
