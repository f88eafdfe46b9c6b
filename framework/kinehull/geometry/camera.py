"""Pinhole camera with OpenCV lens distortion; world to camera is ``x_cam = R X + T`` (metres)."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera.

    name: camera id as in the dataset (``"01"``).
    width, height: image size in pixels.
    K: (3, 3) float64 intrinsics.
    dist: (5,) float64 OpenCV distortion ``k1 k2 p1 p2 k3`` (zeros for none).
    R: (3, 3) float64 world-to-camera rotation.
    T: (3,) float64 world-to-camera translation in metres.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    R: np.ndarray
    T: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        for attr, shape in (("K", (3, 3)), ("R", (3, 3)), ("T", (3,)), ("dist", (5,))):
            # + 0.0 turns -0.0 into 0.0: text formats (OpenCV YAML) drop the sign of zero, and a
            # camera must round-trip through them bit for bit.
            value = np.asarray(getattr(self, attr), dtype=np.float64) + 0.0
            if attr == "dist" and value.size < 5:
                value = np.concatenate([value.ravel(), np.zeros(5 - value.size)])
            value = value.reshape(shape) if value.size == np.prod(shape) else value
            if value.shape != shape:
                raise ValueError(f"camera {self.name!r}: {attr} has shape {value.shape}, expected {shape}")
            value.setflags(write=False)
            object.__setattr__(self, attr, value)
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera {self.name!r}: image size {self.width}x{self.height} is not positive")

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, ``-Rᵀ T``."""
        return -self.R.T @ self.T

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    @property
    def projection_matrix(self) -> np.ndarray:
        """(3, 4) ``K [R | T]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.T[:, None]])

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) world -> (N, 3) camera coordinates."""
        return points @ self.R.T + self.T

    def project(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) world -> (N, 2) pixel coordinates (x right, y down), with distortion.

        Points behind the camera get NaN.
        """
        xc = self.to_camera(np.asarray(points, dtype=np.float64))
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = xc[:, :2] / z[:, None]
        xy[z <= 1e-9] = np.nan
        if self.has_distortion:
            xy = distort(xy, self.dist)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def depth(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) world -> (N,) depth along the optical axis."""
        return self.to_camera(points)[:, 2]

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """pixels: (N, 2) -> (N, 3) unit ray directions in world coordinates (undistorted)."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.has_distortion:
            norm = undistort(
                cv2.undistortPoints(pixels[:, None, :], self.K, self.dist).reshape(-1, 2), pixels, self.K, self.dist
            )
        else:
            norm = (pixels - self.K[:2, 2]) @ np.linalg.inv(self.K[:2, :2]).T
        d_cam = np.hstack([norm, np.ones((len(norm), 1))])
        d = d_cam @ self.R  # Rᵀ applied to each row
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """pixels: (N, 2) -> (N,) bool, inside ``[margin, size - 1 - margin]`` (NaN is outside)."""
        x, y = pixels[:, 0], pixels[:, 1]
        with np.errstate(invalid="ignore"):
            return (x >= margin) & (y >= margin) & (x <= self.width - 1 - margin) & (y <= self.height - 1 - margin)

    def with_pose(self, R: np.ndarray, T: np.ndarray) -> Camera:
        """The same camera at another pose."""
        return Camera(self.name, self.width, self.height, self.K, R, T, self.dist)

    def equals(self, other: Camera) -> bool:
        """Exact equality of name, size and every matrix."""
        return (
            self.name == other.name
            and (self.width, self.height) == (other.width, other.height)
            and all(np.array_equal(getattr(self, a), getattr(other, a)) for a in ("K", "R", "T", "dist"))
        )


def distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """xy: (N, 2) normalised undistorted coords -> (N, 2) distorted, OpenCV's 5-term model."""
    k1, k2, p1, p2, k3 = dist[:5]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def undistort(guess: np.ndarray, pixels: np.ndarray, K: np.ndarray, dist: np.ndarray, steps: int = 3) -> np.ndarray:
    """Newton refinement of normalised undistorted coords (N, 2) so that ``distort`` maps them onto
    ``pixels`` (N, 2): OpenCV's fixed 5 iterations leave ~0.07 px at k1 = -0.3."""
    target = (pixels - K[:2, 2]) @ np.linalg.inv(K[:2, :2]).T
    x, eps = guess.copy(), 1e-7
    for _ in range(steps):
        J = np.stack([(distort(x + e, dist) - distort(x - e, dist)) / (2 * eps) for e in np.eye(2) * eps], axis=2)
        x -= np.linalg.solve(J, (distort(x, dist) - target)[:, :, None])[:, :, 0]
    return x


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R, T) for a camera at ``center`` looking at ``target``.

    Camera axes follow OpenCV: x right, y down, z forward. ``up`` defaults to world +Z.
    """
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ center
