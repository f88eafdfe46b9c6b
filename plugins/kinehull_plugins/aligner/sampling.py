"""Bilinear image sampling with the exact derivative of the interpolant, for many cameras at once."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Samples:
    """values: (P, K) float64 bilinear samples. grad: (P, K, 2) their d/du, d/dv, or None."""

    values: np.ndarray
    grad: np.ndarray | None


def bilinear(table: np.ndarray, cam_index: np.ndarray, uv: np.ndarray, derivative: bool = True) -> Samples:
    """Bilinear samples of a (C, H, W, K) table (or (C, H, W), as K = 1) at P points.

    table: float32, float64 or uint8 (sampled as float32: the same values as its float32 copy).
    cam_index: (P,) int camera of each sample; uv: (P, 2) pixels (finite). ``uv`` is clamped to the
    image and a clamped axis gets derivative 0 (callers extend values beyond the image themselves).
    The derivative is that of the bilinear interpolant itself, so analytic and finite-difference
    Jacobians agree and no gradient images are stored. Not ``cv2.remap``: it quantises sub-pixel
    positions to 1/32 px, a step function at the scale of the final LM steps.
    Cost: 4 row gathers of K floats per point plus ~15 (P, K) array operations.
    """
    C, H, W = table.shape[:3]
    u, v = uv[:, 0], uv[:, 1]
    x = u.clip(0.0, W - 1.0)
    y = v.clip(0.0, H - 1.0)
    x0 = np.minimum(x.astype(np.intp), W - 2)  # x >= 0, so truncation is floor
    y0 = np.minimum(y.astype(np.intp), H - 2)
    fx, fy = x - x0, y - y0
    base = (cam_index * H + y0) * W + x0
    if table.ndim == 3:
        # One channel: 1-D gathers and arithmetic (2-D (P, 1) arrays cost ~2x more).
        flat = table.ravel()
    else:
        flat = table.reshape(C * H * W, -1)
        fx, fy = fx[:, None], fy[:, None]
    v00, v01 = flat.take(base, axis=0), flat.take(base + 1, axis=0)
    v10, v11 = flat.take(base + W, axis=0), flat.take(base + W + 1, axis=0)
    if flat.dtype == np.uint8:
        # As float32 (exact for 0..255): the same arithmetic, so the same values, as a float32 table.
        v00, v01, v10, v11 = (a.astype(np.float32) for a in (v00, v01, v10, v11))
    d_top, d_bottom = v01 - v00, v11 - v10
    top = v00 + fx * d_top
    bottom = v10 + fx * d_bottom
    value = top + fy * (bottom - top)
    if table.ndim == 3:
        value = value[:, None]
    if not derivative:
        return Samples(value, None)
    gx = d_top + fy * (d_bottom - d_top)
    gy = bottom - top
    if table.ndim == 3:
        gx, gy = gx[:, None], gy[:, None]
    grad = np.stack([gx, gy], axis=-1)
    grad[(u < 0) | (u > W - 1), :, 0] = 0.0
    grad[(v < 0) | (v > H - 1), :, 1] = 0.0
    return Samples(value, grad)
