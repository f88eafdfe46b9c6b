"""Accuracy metrics: motion errors, volume IoU, occupancy of analytic shapes, Chamfer distance.

Inputs in metres; translation and Chamfer results in millimetres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from kinehull.geometry.rigid import motion_error
from kinehull_plugins.hull.carving import Grid


def motion_errors(M_est: np.ndarray, M_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M_est, M_true: (F, 4, 4) -> rotation error (F,) degrees and translation error (F,) mm.

    The rotation error is the angle of ``R_estᵀ R_true``; the translation error ``|t_est - t_true|``
    (it depends on the world origin, as the poses do).
    """
    M_est, M_true = np.asarray(M_est, dtype=np.float64), np.asarray(M_true, dtype=np.float64)
    if M_est.shape != M_true.shape or M_est.shape[-2:] != (4, 4):
        raise ValueError(f"motion shapes {M_est.shape} and {M_true.shape} differ or are not (..., 4, 4)")
    rot, trans = motion_error(M_est, M_true)
    return rot, trans * 1000.0


def point_errors(M_est: np.ndarray, M_true: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(F,) RMS distance (mm) between ``points`` (N, 3) moved by each estimated and true motion.

    Origin independent, unlike the translation error: the error a user sees on the object.
    """
    d = points @ np.swapaxes(M_est[:, :3, :3], 1, 2) + M_est[:, None, :3, 3]
    d -= points @ np.swapaxes(M_true[:, :3, :3], 1, 2) + M_true[:, None, :3, 3]
    return np.sqrt((d**2).sum(-1).mean(-1)) * 1000.0


def volume_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two occupancy grids of the same shape (bool or fractional 0..1); 1.0 if both are empty."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"occupancy grids differ in shape: {a.shape} vs {b.shape}")
    union = np.maximum(a, b).sum()
    return 1.0 if union == 0 else float(np.minimum(a, b).sum() / union)


def occupancy_from_inside(
    grid: Grid, inside: Callable[[np.ndarray], np.ndarray], supersample: int = 1, chunk: int = 1 << 20
) -> np.ndarray:
    """Occupancy of an analytic shape on ``grid``.

    inside: (N, 3) points -> (N,) bool. supersample 1: (nx, ny, nz) bool at voxel centres (what
    ``carve`` tests); s > 1: float fraction of s³ sub-voxel samples inside, for partial volumes.
    """
    s = int(supersample)
    total = int(np.prod(grid.shape))
    off = ((np.arange(s) + 0.5) / s - 0.5) * grid.voxel_size
    sub = np.stack(np.meshgrid(off, off, off, indexing="ij"), -1).reshape(-1, 3)
    out = np.zeros(total, dtype=np.float64 if s > 1 else bool)
    step = max(1, chunk // len(sub))
    for start in range(0, total, step):
        c = grid.centres(start, min(total, start + step))
        hits = np.asarray(inside((c[:, None] + sub).reshape(-1, 3)), dtype=bool).reshape(len(c), len(sub))
        out[start : start + len(c)] = hits.mean(1) if s > 1 else hits[:, 0]
    return out.reshape(grid.shape)


def chamfer(a: np.ndarray, b: np.ndarray, reduce: str = "mean") -> float:
    """Symmetric Chamfer distance (mm) between point sets a (N, 3) and b (M, 3) in metres.

    ``(mean_a d(a, b) + mean_b d(b, a)) / 2`` with nearest-neighbour distances d (``reduce="mean"``),
    or the Hausdorff distance ``max(max_a d, max_b d)`` (``reduce="max"``).
    """
    a, b = np.asarray(a, dtype=np.float64).reshape(-1, 3), np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"chamfer of empty point sets ({len(a)} and {len(b)} points)")
    dab = cKDTree(b).query(a)[0]
    dba = cKDTree(a).query(b)[0]
    if reduce == "mean":
        return float((dab.mean() + dba.mean()) / 2 * 1000.0)
    if reduce == "max":
        return float(max(dab.max(), dba.max()) * 1000.0)
    raise ValueError(f"reduce must be 'mean' or 'max', not {reduce!r}")


def surface_points(occupancy: np.ndarray, grid: Grid) -> np.ndarray:
    """(K, 3) centres of occupied voxels with at least one empty 6-neighbour (for Chamfer)."""
    occ = np.pad(np.asarray(occupancy, dtype=bool), 1)
    inner = occ[1:-1, 1:-1, 1:-1]
    full = inner.copy()
    for ax in range(3):
        for sh in (-1, 1):
            full &= np.roll(occ, sh, axis=ax)[1:-1, 1:-1, 1:-1]
    ijk = np.argwhere(inner & ~full)
    return grid.origin + ijk * grid.voxel_size
