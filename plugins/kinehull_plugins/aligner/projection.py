"""Projection of points into a whole camera rig at once, with its analytic Jacobian on demand."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from kinehull.geometry.camera import Camera


@dataclass(frozen=True, eq=False)
class CameraArrays:
    """The C cameras of a rig stacked for vectorised projection (pinhole + OpenCV 5-term distortion).

    R: (C, 3, 3), T: (C, 3), K2: (C, 2, 2) upper-left of K, pp: (C, 2) principal point, dist: (C, 5).
    pinhole_rows: (C, 9) ``[K00 R_0 + K01 R_1, K10 R_0 + K11 R_1, R_2]`` (R_k the rows of R), the
    per-camera part of the pinhole Jacobian.
    """

    R: np.ndarray
    T: np.ndarray
    K2: np.ndarray
    pp: np.ndarray
    dist: np.ndarray
    pinhole_rows: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        K, R = self.K2, self.R
        rows = [K[:, 0, :1] * R[:, 0] + K[:, 0, 1:] * R[:, 1], K[:, 1, :1] * R[:, 0] + K[:, 1, 1:] * R[:, 1], R[:, 2]]
        object.__setattr__(self, "pinhole_rows", np.concatenate(rows, axis=1))

    @staticmethod
    def of(cameras: Sequence[Camera]) -> CameraArrays:
        return CameraArrays(
            np.stack([c.R for c in cameras]),
            np.stack([c.T for c in cameras]),
            np.stack([c.K[:2, :2] for c in cameras]),
            np.stack([c.K[:2, 2] for c in cameras]),
            np.stack([c.dist for c in cameras]),
        )

    def project(self, points: np.ndarray) -> Projection:
        """points: (N, 3) world -> their ``Projection`` in every camera: one (N, 3) x (3, 3C)
        product and ~15 elementwise operations on (N, C) arrays (more with distortion)."""
        N, C = len(points), len(self.R)
        xc = (points @ self.R.transpose(2, 0, 1).reshape(3, 3 * C)).reshape(N, C, 3) + self.T
        z = xc[..., 2]
        front = z > 1e-9
        inv = 1.0 / np.where(front, z, 1.0)
        x, y = xc[..., 0] * inv, xc[..., 1] * inv
        xd, yd = (x, y) if not np.any(self.dist) else _distort(x, y, self.dist)
        K = self.K2
        uv = np.empty((N, C, 2))
        uv[..., 0] = K[:, 0, 0] * xd + K[:, 0, 1] * yd + self.pp[:, 0]
        uv[..., 1] = K[:, 1, 0] * xd + K[:, 1, 1] * yd + self.pp[:, 1]
        uv[~front] = np.nan
        return Projection(self, uv.reshape(-1, 2), front.ravel(), x.ravel(), y.ravel(), inv.ravel())


def _distort(x: np.ndarray, y: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV 5-term distortion of normalised coordinates (..., C), dist (C, 5)."""
    k1, k2, p1, p2, k3 = dist.T
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y


@dataclass(frozen=True, eq=False)
class Projection:
    """N points in C cameras, flattened to P = N*C pairs in (point, camera) order.

    uv: (P, 2) pixels (NaN behind a camera). front: (P,) bool, in front of the camera.
    x, y, inv_z: (P,) undistorted normalised coordinates and 1/depth, kept for ``derivative``.
    """

    rig: CameraArrays
    uv: np.ndarray
    front: np.ndarray
    x: np.ndarray
    y: np.ndarray
    inv_z: np.ndarray

    def derivative(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d u / d X and d v / d X, each (k, 3), of the pairs with flat indices ``pairs`` (k,).

        Only for the pairs a caller needs (those with a non-zero residual), written out row by row
        (numpy runs stacks of tiny matrix products ~10x slower). 0 behind a camera.
        """
        rig = self.rig
        C = len(rig.R)
        cam = pairs % C
        x, y, inv = self.x[pairs, None], self.y[pairs, None], self.inv_z[pairs, None] * self.front[pairs, None]
        if not np.any(rig.dist):
            # Pinhole: du/dX = (K00 R_0 + K01 R_1 - u' R_2) / z with u' = K00 x + K01 y, likewise v:
            # one gather of 9 numbers per pair.
            rows = rig.pinhole_rows[cam]
            k = rig.K2[cam]
            u_ = k[:, 0, :1] * x + k[:, 0, 1:] * y
            v_ = k[:, 1, :1] * x + k[:, 1, 1:] * y
            return (rows[:, :3] - u_ * rows[:, 6:]) * inv, (rows[:, 3:6] - v_ * rows[:, 6:]) * inv
        R = rig.R[cam]  # (k, 3, 3)
        # d(x, y)/dX = (R_0 - x R_2) / z, (R_1 - y R_2) / z.
        dx = (R[:, 0] - x * R[:, 2]) * inv
        dy = (R[:, 1] - y * R[:, 2]) * inv
        k1, k2, p1, p2, k3 = (rig.dist[cam, i : i + 1] for i in range(5))
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        j00 = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        j01 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        j11 = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        dx, dy = j00 * dx + j01 * dy, j01 * dx + j11 * dy
        K = rig.K2[cam]
        return K[:, 0, 0:1] * dx + K[:, 0, 1:2] * dy, K[:, 1, 0:1] * dx + K[:, 1, 1:2] * dy
