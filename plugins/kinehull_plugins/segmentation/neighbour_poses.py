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
    before, after = Rotation.from_matrix(P[:-2, :3, :3]), Rotation.from_matrix(P[2:, :3, :3])
    out[1:-1, :3, :3] = (before * Rotation.from_rotvec(0.5 * (before.inv() * after).as_rotvec())).as_matrix()
    at = _about(P, c)
    out[1:-1, :3, 3] = (at[:-2] + at[2:]) / 2 - out[1:-1, :3, :3] @ c
    out[1:-1, 3] = [0, 0, 0, 1]
    out[0] = P[1] @ invert(P[2]) @ P[1]
    out[-1] = P[-2] @ invert(P[-3]) @ P[-2]
    return out


def pose_gaps(a: np.ndarray, b: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the rotation (degrees) between poses a and b (F, 4, 4), and how far apart (metres)
    they carry ``centre`` (3,)."""
    deg = rotation_angle_deg(np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3])
    return deg, np.linalg.norm(_about(a, centre) - _about(b, centre), axis=1)
