"""Camera rigs: a ring of cameras around the capture volume, looking inwards."""

from __future__ import annotations

import numpy as np

from kinehull.geometry.camera import Camera, look_at


def _volume_points(radius: float, height: float) -> np.ndarray:
    """(M, 3) points on the surface of the vertical cylinder that must stay in view."""
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    return np.concatenate([np.column_stack([ring, np.full(len(ring), z)]) for z in (0.0, height)])


def ring_rig(
    n_cameras: int = 8,
    width: int = 320,
    height: int = 240,
    focal: float | None = None,
    radius: float = 4.0,
    camera_height: float = 1.6,
    look_at_height: float = 0.95,
    distortion: float | np.ndarray | None = None,
    volume_radius: float = 0.9,
    volume_height: float = 2.1,
    start_angle_deg: float = 90.0,
) -> list[Camera]:
    """Cameras on a horizontal circle around the world Z axis, all looking at ``(0, 0, look_at_height)``.

    Camera k sits at azimuth ``start_angle_deg + 360 k / n`` (degrees from +X, counter-clockwise seen
    from above); the default puts camera "00" in front of a subject facing +Y. Names "00", "01", ...
    focal: pixels; None picks the largest focal length that keeps the whole volume cylinder
    (``volume_radius``, ``0..volume_height``) inside every image with a 3 % margin.
    distortion: None, a k1 coefficient (float) or a (5,) OpenCV ``k1 k2 p1 p2 k3`` for every camera.
    """
    if distortion is None:
        dist = np.zeros(5)
    elif np.isscalar(distortion):
        dist = np.array([float(distortion), 0, 0, 0, 0])
    else:
        dist = np.asarray(distortion, float).ravel()
    poses = []
    for k in range(n_cameras):
        phi = np.radians(start_angle_deg) + 2 * np.pi * k / n_cameras
        centre = np.array([radius * np.cos(phi), radius * np.sin(phi), camera_height])
        poses.append(look_at(centre, np.array([0.0, 0.0, look_at_height])))
    if focal is None:
        # The rig is rotationally symmetric: camera 0 decides for all of them.
        R, T = poses[0]
        xc = _volume_points(volume_radius, volume_height) @ R.T + T
        xy = np.abs(xc[:, :2] / xc[:, 2:3])
        focal = 0.97 * min((width / 2) / xy[:, 0].max(), (height / 2) / xy[:, 1].max())
    K = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return [Camera(f"{k:02d}", width, height, K, R, T, dist) for k, (R, T) in enumerate(poses)]
