"""Rigid motions as 4x4 matrices and 6-vectors ``(rotation vector, translation)``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def to_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R: (3, 3), t: (3,) -> (4, 4) homogeneous motion ``X -> R X + t``."""
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def from_params(p: np.ndarray) -> np.ndarray:
    """p: (6,) ``(rotvec, t)`` -> (4, 4)."""
    return to_matrix(Rotation.from_rotvec(p[:3]).as_matrix(), p[3:6])


def to_params(M: np.ndarray) -> np.ndarray:
    """M: (4, 4) -> (6,) ``(rotvec, t)``."""
    return np.concatenate([Rotation.from_matrix(M[:3, :3]).as_rotvec(), M[:3, 3]])


def apply(M: np.ndarray, points: np.ndarray) -> np.ndarray:
    """M: (4, 4), points: (N, 3) -> (N, 3)."""
    return points @ M[:3, :3].T + M[:3, 3]


def invert(M: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) motion."""
    R = M[:3, :3]
    return to_matrix(R.T, -R.T @ M[:3, 3])


def to_reference(frames: list[np.ndarray], poses: np.ndarray) -> np.ndarray:
    """(sum N_f, ..., 3) every frame's points ``frames`` (F arrays (N_f, ..., 3)) carried back to the
    reference frame by ``poses`` (F, 4, 4), ``X_f = M_f X_ref``."""
    if not len(frames):
        return np.zeros((0, 3))
    return np.concatenate([apply(invert(M), x) for x, M in zip(frames, poses)])


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """R: (..., 3, 3) -> (...,) rotation angle in degrees.

    atan2 of the sine (from the skew part) and cosine (from the trace): accurate near 0 and 180
    degrees, where arccos of the trace alone loses digits.
    """
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.degrees(np.arctan2(np.linalg.norm(w, axis=-1) / 2, cos))


def motion_error(M_est: np.ndarray, M_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M_est, M_true: (..., 4, 4) -> rotation error (deg) and translation error (same unit as t)."""
    dR = np.swapaxes(M_est[..., :3, :3], -1, -2) @ M_true[..., :3, :3]
    return rotation_angle_deg(dR), np.linalg.norm(M_est[..., :3, 3] - M_true[..., :3, 3], axis=-1)


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``skew(v) @ x == cross(v, x)``."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def rotvec_matrix(w: np.ndarray) -> np.ndarray:
    """(3,) rotation vector -> (3, 3) rotation (Rodrigues), exact near 0."""
    th = float(np.linalg.norm(w))
    Wx = skew(w)
    if th < 1e-6:
        return np.eye(3) + Wx + 0.5 * (Wx @ Wx)
    return np.eye(3) + np.sin(th) / th * Wx + (1 - np.cos(th)) / th**2 * (Wx @ Wx)


def right_jacobian(w: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) right Jacobians J_r(w) of SO(3): ``d(R(w) v)/dw = -R(w) [v]x J_r(w)``,
    exact at any ``w`` (a batch at once: forward kinematics needs one per ball joint)."""
    w = np.asarray(w, dtype=np.float64)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    Wx = skew(w)
    small = th < 1e-6  # the series' first terms, where the closed form loses precision
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5, (1 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) - a * Wx + b * (Wx @ Wx)


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (m, 3) arrays (np.cross is ~3x slower at this size)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
