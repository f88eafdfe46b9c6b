"""The pose of a frame that its neighbouring frames predict, to restart a part's alignment that fell
into a wrong basin (the EM's repair step), on plain arrays.

A limb that turns 30 degrees a frame is sometimes aligned into a wrong local minimum in a frame or
two while its neighbours are right; started from what the neighbours predict, the same aligner
finds the right one. Poses are (F, 4, 4), ``X_t = poses[t] X_ref``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import invert, rotation_angle_deg


def _about(poses: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(F, 3) where each pose carries ``centre`` (3,) (reference-frame point)."""
    return poses[:, :3, :3] @ centre + poses[:, :3, 3]


def neighbour_poses(poses: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(F, 4, 4) each frame's pose as its neighbours predict it, from poses (F, 4, 4), F >= 3.

    Interior frames: midway between t-1 and t+1, the rotation half way along the geodesic (slerp)
    and ``centre`` (3,), the part's reference-frame centroid, moved to the middle of its two
    positions. About the part's own centre, not the world origin: a limb turning about a joint a
    metre from the origin would otherwise be predicted tens of centimetres off (chord for arc). The
    end frames: constant velocity from their two nearest frames (exact for a steady screw motion).
    """
    P = np.asarray(poses, dtype=np.float64)
    F = len(P)
    if F < 3:
        raise ValueError(f"neighbour predictions need at least 3 frames, got {F}")
    c = np.asarray(centre, dtype=np.float64)
    out = np.empty_like(P)
    out[1:-1] = between(P[:-2], P[2:], 0.5, c)
    out[0] = P[1] @ invert(P[2]) @ P[1]
    out[-1] = P[-2] @ invert(P[-3]) @ P[-2]
    return out


def between(a: np.ndarray, b: np.ndarray, w: float | np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(K, 4, 4) poses the share ``w`` (scalar or (K,)) of the way from ``a`` to ``b`` (K, 4, 4):
    the rotation along the geodesic (slerp), and ``centre`` (3,), a reference-frame point of the
    part, carried along the chord between its two positions (about the part, not the world origin)."""
    w = np.broadcast_to(np.asarray(w, dtype=np.float64), (len(a),))
    ra, rb = Rotation.from_matrix(a[:, :3, :3]), Rotation.from_matrix(b[:, :3, :3])
    out = np.zeros((len(a), 4, 4))
    out[:, :3, :3] = (ra * Rotation.from_rotvec(w[:, None] * (ra.inv() * rb).as_rotvec())).as_matrix()
    at_a, at_b = _about(a, centre), _about(b, centre)
    out[:, :3, 3] = at_a + w[:, None] * (at_b - at_a) - out[:, :3, :3] @ centre
    out[:, 3, 3] = 1.0
    return out


def pose_gaps(a: np.ndarray, b: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the rotation (degrees) between poses a and b (F, 4, 4), and how far apart (metres)
    they carry ``centre`` (3,)."""
    deg = rotation_angle_deg(np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3])
    return deg, np.linalg.norm(_about(a, centre) - _about(b, centre), axis=1)
