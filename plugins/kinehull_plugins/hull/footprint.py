"""Conservative footprints of axis-aligned boxes in one camera, and what a silhouette says about them.

A box stands for all the voxel centres of an octree cell. ``box_pixels`` bounds the pixels that
``np.rint(camera.project(p))`` can give for any point p of the box, and ``PassTable`` answers in
O(1) whether every pixel of such a rectangle passes a silhouette test, or none does. Both err only
on the safe side (a larger rectangle, "undecided"), so a cell they decide is decided exactly as
each of its voxels would be.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from kinehull.geometry.camera import Camera

#: Pixels added to each side of a projected box before rounding: covers the float error between
#: projecting the box corners and projecting each voxel centre (~1e-12 px) with a wide margin.
_EPS_PX = 1e-6
#: Depth above which ``Camera.project`` (which rejects z <= 1e-9) certainly projects a point.
_Z_FRONT = 1e-6

#: The 8 corners of the unit cube, (8, 3).
_CORNERS = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=np.float64)


@dataclass(frozen=True)
class BoxPixels:
    """Integer pixel rectangles ``[u0, u1] x [v0, v1]`` (inclusive, (K,) each) holding the rounded
    projection of every point of K boxes, with the boxes' depth range (K,) ``zmin``, ``zmax``.
    ``front``: the whole box is in front of the camera (the rectangle is only valid there);
    ``behind``: no point of the box projects (all get the out-of-image value)."""

    u0: np.ndarray
    u1: np.ndarray
    v0: np.ndarray
    v1: np.ndarray
    zmin: np.ndarray
    front: np.ndarray
    behind: np.ndarray


def box_pixels(camera: Camera, lo: np.ndarray, extent: float) -> BoxPixels:
    """lo: (K, 3) min corners of cubes of edge ``extent`` (metres) -> their ``BoxPixels``.

    In front of the camera a perspective projection maps the cube onto the convex hull of its
    corners' images, so the corners bound the undistorted normalised coordinates; lens distortion
    is then bounded by interval arithmetic over that rectangle, and ``np.rint`` is monotone.
    """
    # Corner-major (8, K) coordinates: the reductions over the corners run along contiguous rows.
    x, y, z = (lo @ camera.R.T + camera.T).T[:, None, :] + ((_CORNERS * extent) @ camera.R.T).T[:, :, None]
    zmin, zmax = z.min(axis=0), z.max(axis=0)
    front = zmin > _Z_FRONT
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(front, z, 1.0)
    xn, yn = x * inv, y * inv
    xl, xh, yl, yh = xn.min(axis=0), xn.max(axis=0), yn.min(axis=0), yn.max(axis=0)
    if camera.has_distortion:
        xl, xh, yl, yh = _distort_interval(xl, xh, yl, yh, camera.dist)
    K = camera.K
    ul, uh = _affine_interval(K[0, 0], K[0, 1], K[0, 2], xl, xh, yl, yh)
    vl, vh = _affine_interval(K[1, 0], K[1, 1], K[1, 2], xl, xh, yl, yh)
    w, h = camera.width, camera.height
    rect = np.rint(np.stack([ul - _EPS_PX, uh + _EPS_PX, vl - _EPS_PX, vh + _EPS_PX]))
    # Everything beyond the image edge reads the same out-of-image value: clip to one pixel past it.
    # A NaN (only from float overflow far off the image) widens the rectangle to the whole image.
    edge = np.array([[-1], [w], [-1], [h]])
    rect = np.clip(np.where(np.isnan(rect), edge, rect), -1, np.array([[w], [w], [h], [h]]))
    u0, u1, v0, v1 = rect.astype(np.intp)
    return BoxPixels(u0, u1, v0, v1, zmin, front, zmax <= 0)


def _affine_interval(a: float, b: float, c: float, xl, xh, yl, yh) -> tuple[np.ndarray, np.ndarray]:
    """Range of ``a x + b y + c`` over the rectangles ``[xl, xh] x [yl, yh]``."""
    ax = (a * xl, a * xh) if a >= 0 else (a * xh, a * xl)
    by = (b * yl, b * yh) if b >= 0 else (b * yh, b * yl)
    return ax[0] + by[0] + c, ax[1] + by[1] + c


def _mul(al, ah, bl, bh) -> tuple[np.ndarray, np.ndarray]:
    p = np.stack([al * bl, al * bh, ah * bl, ah * bh])
    return p.min(axis=0), p.max(axis=0)


def _square(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    l2, h2 = lo * lo, hi * hi
    return np.where(lo > 0, l2, np.where(hi < 0, h2, 0.0)), np.maximum(l2, h2)


def _scale(k: float, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    return (k * lo, k * hi) if k >= 0 else (k * hi, k * lo)


def _distort_interval(xl, xh, yl, yh, dist: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bounds of ``camera.distort`` (OpenCV's 5-term model) over normalised rectangles, term by term
    as in ``distort``: (xd_lo, xd_hi, yd_lo, yd_hi)."""
    k1, k2, p1, p2, k3 = (float(d) for d in dist[:5])
    x2, y2 = _square(xl, xh), _square(yl, yh)
    r2 = (x2[0] + y2[0], x2[1] + y2[1])
    t = _scale(k3, *r2)
    t = _mul(*r2, t[0] + k2, t[1] + k2)
    t = _mul(*r2, t[0] + k1, t[1] + k1)
    radial = (t[0] + 1, t[1] + 1)
    xy = _mul(xl, xh, yl, yh)
    xr, yr = _mul(xl, xh, *radial), _mul(yl, yh, *radial)
    a, b = _scale(2 * p1, *xy), _scale(p2, r2[0] + 2 * x2[0], r2[1] + 2 * x2[1])
    c, d = _scale(p1, r2[0] + 2 * y2[0], r2[1] + 2 * y2[1]), _scale(2 * p2, *xy)
    return xr[0] + a[0] + b[0], xr[1] + a[1] + b[1], yr[0] + c[0] + d[0], yr[1] + c[1] + d[1]


class PassTable:
    """Summed-area table of a camera's pass image (H, W) bool, padded with one pixel of the
    out-of-image value all round, so that rectangles clipped to ``[-1, W] x [-1, H]`` count exactly
    what unclipped ones would see (every pixel beyond the image reads that same value)."""

    def __init__(self, passes: np.ndarray, outside: bool):
        h, w = passes.shape
        padded = cv2.copyMakeBorder(passes.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=int(outside))
        self.sat = cv2.integral(padded, sdepth=cv2.CV_32S)  # (h + 3, w + 3), a zero first row and column
        self.width, self.height = w, h

    def count(self, u0, u1, v0, v1) -> tuple[np.ndarray, np.ndarray]:
        """Passing pixels and all pixels in the rectangles (already clipped to [-1, W] x [-1, H])."""
        flat, stride = self.sat.ravel(), self.width + 3
        a, b = (v0 + 1) * stride, (v1 + 2) * stride
        n = flat[b + u1 + 2] - flat[a + u1 + 2] - flat[b + u0 + 1] + flat[a + u0 + 1]
        return n, (u1 - u0 + 1) * (v1 - v0 + 1)

    def any_near(self, px: BoxPixels, reach: np.ndarray) -> np.ndarray:
        """(K,) bool: a passing pixel lies within ``reach`` (K,) pixels (Chebyshev) of the rectangles."""
        w, h = self.width, self.height
        # EDT values are float32 square roots: a relative 1e-6 covers their rounding.
        r = np.floor(np.minimum(reach * (1 + 1e-6) + _EPS_PX, w + h)).astype(np.intp)
        n, _ = self.count(
            np.maximum(px.u0 - r, -1), np.minimum(px.u1 + r, w), np.maximum(px.v0 - r, -1), np.minimum(px.v1 + r, h)
        )
        return n > 0
