"""The articulation point of two rigidly moving parts (paper §3.3, Eq. 8-9), on plain numpy arrays.

Motions are (F, 4, 4) arrays with ``X_t = M_t X_ref`` (metres); the joint ``Y`` is returned in the
reference frame's world coordinates. For every frame ``R_A Y + t_A = R_B Y + t_B`` (Eq. 8); stacked,
``[R_A - R_B] Y = [t_B - t_A]`` (Eq. 9), a ``3F x 3`` system solved by SVD. ``R_A - R_B =
R_A (I - R_A^T R_B)`` vanishes on the axis of the relative rotation ``R_A^T R_B``, so when every
relative rotation shares one axis (a hinge) the system has rank 2 and ``Y`` is only known up to the
axis line: then the axis is an output and the point on the line is chosen by an anchor.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

#: s3 / s1 below this is a hinge (rank 2). Exact hinges give ~1e-16; 0.2 deg / 1 mm noise per
#: frame on the studio's elbow and knee exercises gives at most ~0.01, their ball joints (shoulders,
#: hips) at least ~0.2 (docs/joints.md); 0.05 sits between with a margin on both sides.
DEFAULT_RANK_TOL = 0.05
#: The swing weights' scale in robust standard deviations of the frames' swings (``swing_weights``).
#: Measured on seven EM runs of the elbow (five noisy, one noise-free, one body-model exercise):
#: 1.5 against 2.5 (the position weights' spread) gave a median axis error of 1.8 against 3.2 deg,
#: and 1.79 against 1.70 deg on the noise-free one (docs/joints.md).
SWING_SPREAD = 1.5
#: Below this largest relative rotation (degrees) the parts do not move relative to each other.
DEFAULT_MIN_ROTATION_DEG = 2.0


class JointSolveError(ValueError):
    """The motions do not determine a joint (no relative motion, rank < 2, too few frames)."""


@dataclass(frozen=True)
class JointFit:
    """centre: (3,) metres, reference-frame world; axis: (3,) unit hinge axis (rank 2) or None;
    rank: 2 or 3; singular_values: (3,) of the (weighted) Eq. 9 matrix, descending;
    frame_residuals_mm: (F,) ``|M_A Y - M_B Y|`` per frame; residual_mm: their RMS over the frames
    used (weight > 0.5); weights: (F,) frame weights (all 1 for the plain solve); anchor: how the
    point on a hinge line was chosen (``"anchor"``, ``"min-norm"``) or ``"none"`` (rank 3)."""

    centre: np.ndarray
    axis: np.ndarray | None
    rank: int
    singular_values: np.ndarray
    frame_residuals_mm: np.ndarray
    residual_mm: float
    weights: np.ndarray
    anchor: str


def eq9_system(M_A: np.ndarray, M_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M_A, M_B: (F, 4, 4) -> A (F, 3, 3) = R_A - R_B and b (F, 3) = t_B - t_A, one block per frame."""
    M_A, M_B = np.asarray(M_A, dtype=np.float64), np.asarray(M_B, dtype=np.float64)
    if M_A.shape != M_B.shape or M_A.ndim != 3 or M_A.shape[1:] != (4, 4):
        raise JointSolveError(f"motions must both be (F, 4, 4), got {M_A.shape} and {M_B.shape}")
    if not (np.isfinite(M_A).all() and np.isfinite(M_B).all()):
        raise JointSolveError("motions hold NaN or infinite values")
    return M_A[:, :3, :3] - M_B[:, :3, :3], M_B[:, :3, 3] - M_A[:, :3, 3]


def frame_residuals_mm(A: np.ndarray, b: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """A (F, 3, 3), b (F, 3), Y (3,) -> (F,) Eq. 8 mismatch ``|A_k Y - b_k|`` in mm."""
    return np.linalg.norm(A @ Y - b, axis=-1) * 1000.0


def point_mismatch_mm(M_A: np.ndarray, M_B: np.ndarray) -> np.ndarray:
    """(F,) Eq. 8 mismatch per frame (mm) at the one point that both motions move most alike: the
    full least-squares solution of Eq. 9 (no hinge reduction). Small for any two jointed parts,
    hinge or ball; large when no point moves with both (one of the parts is not rigid)."""
    A, b = eq9_system(M_A, M_B)
    Y = np.linalg.lstsq(A.reshape(-1, 3), b.reshape(-1), rcond=None)[0]
    return frame_residuals_mm(A, b, Y)


def _relative_rotvecs(M_A: np.ndarray, M_B: np.ndarray) -> np.ndarray:
    """(F, 3) rotation vectors of ``R_A^T R_B`` (reference-frame coordinates)."""
    R = np.swapaxes(M_A[:, :3, :3], 1, 2) @ M_B[:, :3, :3]
    return np.asarray(Rotation.from_matrix(R).as_rotvec())


def _weighted_solve(
    A: np.ndarray, b: np.ndarray, w: np.ndarray, rank_tol: float
) -> tuple[np.ndarray, np.ndarray | None, int, np.ndarray, str]:
    """SVD least squares of the frame-weighted Eq. 9 -> (min-norm Y, axis or None, rank, singular
    values, anchor name)."""
    sw = np.sqrt(w)[:, None]
    U, s, Vt = np.linalg.svd((A * sw[..., None]).reshape(-1, 3), full_matrices=False)
    if s[0] <= 0 or s[1] < rank_tol * s[0]:
        sv = np.array2string(s, precision=3)
        raise JointSolveError(
            f"the motions fix the joint only to a plane or not at all (singular values {sv}, "
            f"rank < 2 at tolerance {rank_tol}): the parts rotate about no common point"
        )
    rank = 2 if s[2] < rank_tol * s[0] else 3
    coef = U[:, :rank].T @ (b * sw).reshape(-1) / s[:rank]
    Y = Vt[:rank].T @ coef  # min-norm solution on the kept components
    if rank == 3:
        return Y, None, 3, s, "none"
    return Y, Vt[2], 2, s, "min-norm"


def anchored(fit: JointFit, anchor: np.ndarray, how: str = "anchor") -> JointFit:
    """The hinge's point on its axis line nearest ``anchor`` (3,), metres; a ball joint unchanged.
    how: the name recorded in ``fit.anchor``."""
    if fit.axis is None:
        return fit
    a = fit.axis
    centre = fit.centre + float(np.dot(np.asarray(anchor, dtype=np.float64) - fit.centre, a)) * a
    return replace(fit, centre=centre, anchor=how)


def _check_motion(M_A: np.ndarray, M_B: np.ndarray, min_frames: int, min_rotation_deg: float) -> np.ndarray:
    """Errors for too few frames or no relative rotation; returns (F, 3) relative rotation vectors."""
    F = len(M_A)
    if F < min_frames:
        raise JointSolveError(
            f"{F} frame(s): a joint needs at least {min_frames} (a ball and a hinge differ only then)"
        )
    w = _relative_rotvecs(M_A, M_B)
    biggest = float(np.degrees(np.linalg.norm(w, axis=1).max()))
    if biggest < min_rotation_deg:
        raise JointSolveError(
            f"the parts rotate at most {biggest:.3g} deg relative to each other (< {min_rotation_deg} deg): "
            "no joint can be located"
        )
    return w


def _fit(
    M_A: np.ndarray,
    M_B: np.ndarray,
    w: np.ndarray,
    rotvecs: np.ndarray,
    rank_tol: float,
    anchor: np.ndarray | None,
) -> JointFit:
    A, b = eq9_system(M_A, M_B)
    Y, axis, rank, s, how = _weighted_solve(A, b, w, rank_tol)
    if axis is not None and float(np.dot(w @ rotvecs, axis)) < 0:
        axis = -axis  # positive rotation of B relative to A about the axis
    r = frame_residuals_mm(A, b, Y)  # the same anywhere on a hinge's line
    used = w > 0.5
    fit = JointFit(Y, axis, rank, s, r, float(np.sqrt(np.mean(r[used] ** 2))), w, how)
    return fit if anchor is None else anchored(fit, anchor)


def joint_fit(
    M_A: np.ndarray,
    M_B: np.ndarray,
    *,
    rank_tol: float = DEFAULT_RANK_TOL,
    anchor: np.ndarray | None = None,
    min_frames: int = 3,
    min_rotation_deg: float = DEFAULT_MIN_ROTATION_DEG,
) -> JointFit:
    """Least-squares joint of parts A and B over all frames (Eq. 9 by SVD).

    M_A, M_B: (F, 4, 4); anchor: (3,) metres or None, the point whose nearest point on a hinge line
    is returned (None: the min-norm point, ``fit.anchor == "min-norm"``). Raises JointSolveError
    for fewer than ``min_frames`` frames, a largest relative rotation under ``min_rotation_deg``
    or a system of rank < 2.
    """
    A, _ = eq9_system(M_A, M_B)
    rotvecs = _check_motion(np.asarray(M_A), np.asarray(M_B), min_frames, min_rotation_deg)
    return _fit(M_A, M_B, np.ones(len(A)), rotvecs, rank_tol, None if anchor is None else np.asarray(anchor, float))


def robust_joint_fit(
    M_A: np.ndarray,
    M_B: np.ndarray,
    *,
    rank_tol: float = DEFAULT_RANK_TOL,
    anchor: np.ndarray | None = None,
    min_frames: int = 3,
    min_rotation_deg: float = DEFAULT_MIN_ROTATION_DEG,
    scale_mm: float = 2.0,
    swing_scale_deg: float = 2.0,
    trials: int = 200,
    iterations: int = 20,
    seed: int = 0,
) -> JointFit:
    """Like :func:`joint_fit`, resisting frames whose motions are wrong.

    A least-median-of-squares seed (``trials`` random triples of frames, ``seed``), then
    iteratively reweighted least squares with Cauchy weights ``1 / (1 + (r / c)^2)`` per frame,
    ``c = max(scale_mm, 2.5 * 1.4826 * median(r))``: a frame whose Eq. 8 mismatch is many ``c``
    off barely counts. Then the same for the rotations (``swing_weights``, ``swing_scale_deg``;
    0: off): a frame whose relative rotation swings far off the axis that the others share
    counts less, kept when the fit with these weights is a hinge (a ball's frames share no axis).
    Frames with weight <= 0.5 are left out of ``residual_mm``.
    """
    M_A, M_B = np.asarray(M_A, dtype=np.float64), np.asarray(M_B, dtype=np.float64)
    A, b = eq9_system(M_A, M_B)
    rotvecs = _check_motion(M_A, M_B, min_frames, min_rotation_deg)
    F = len(A)
    rng = np.random.default_rng(seed)
    best, best_med = None, np.inf
    for _ in range(trials):
        pick = rng.choice(F, size=min(3, F), replace=False)
        Y = np.linalg.lstsq(A[pick].reshape(-1, 3), b[pick].reshape(-1), rcond=None)[0]
        med = float(np.median(frame_residuals_mm(A, b, Y)))
        if med < best_med:
            best, best_med = Y, med
    assert best is not None
    r = frame_residuals_mm(A, b, best)
    w = np.ones(F)
    for _ in range(iterations):
        c = max(scale_mm, 2.5 * 1.4826 * float(np.median(r)))
        w_new = 1.0 / (1.0 + (r / c) ** 2)
        Y = _weighted_solve(A, b, w_new, rank_tol)[0]
        r = frame_residuals_mm(A, b, Y)
        if np.allclose(w_new, w, atol=1e-6):
            break
        w = w_new
    at = None if anchor is None else np.asarray(anchor, float)
    if swing_scale_deg > 0:
        # A hinge's frames should share one axis, a ball's need not: kept only when the result is a hinge.
        hinged = _fit(M_A, M_B, swing_weights(A, M_A, M_B, w, swing_scale_deg, iterations), rotvecs, rank_tol, at)
        if hinged.axis is not None:
            return hinged
    return _fit(M_A, M_B, w, rotvecs, rank_tol, at)


def swing_deg(rel: Rotation, axis: np.ndarray) -> np.ndarray:
    """(F,) how far (degrees) each of the F relative rotations ``rel`` is from a rotation about the
    unit ``axis`` (3,): the angle of its swing, what is left after its twist about the axis."""
    q = rel.as_quat()  # (x, y, z, w)
    twist = Rotation.from_rotvec((2 * np.arctan2(q[:, :3] @ axis, q[:, 3]))[:, None] * axis)
    return np.degrees(np.linalg.norm((twist.inv() * rel).as_rotvec(), axis=1))


def swing_weights(
    A: np.ndarray, M_A: np.ndarray, M_B: np.ndarray, w: np.ndarray, scale_deg: float, iterations: int
) -> np.ndarray:
    """(F,) frame weights ``w`` (F,) times Cauchy weights of each frame's swing (``swing_deg``) off
    the axis the weighted frames share (the least singular vector of the weighted Eq. 9 matrix,
    A (F, 3, 3)), reweighted until they settle; scale ``c = max(scale_deg, SWING_SPREAD * 1.4826 *
    median)``.

    Why: the Eq. 8 mismatch that the position weights test is small for a wrong forearm pose that
    still carries the elbow (measured on the noisy elbow: a run of frames at full flexion turned
    30-117 degrees off with the joint 2-30 cm off, the worst of them also swung 32 degrees off the
    hinge at 2 cm). Such a frame tilts a hinge's axis, and its rank-3 component makes the hinge
    look like a ball. For a ball joint every frame swings off any one axis, so the scale, taken
    from the median swing, stays large and the weights near even (the studio's balls keep s3/s1
    within 0.03 of their unweighted value)."""
    rel = Rotation.from_matrix(np.swapaxes(M_A[:, :3, :3], 1, 2) @ M_B[:, :3, :3])
    out = w
    for _ in range(iterations):
        sw = np.sqrt(out)[:, None, None]
        axis = np.linalg.svd((A * sw).reshape(-1, 3), full_matrices=False)[2][2]
        swing = swing_deg(rel, axis)
        c = max(scale_deg, SWING_SPREAD * 1.4826 * float(np.median(swing)))
        new = w / (1.0 + (swing / c) ** 2)
        if np.allclose(new, out, atol=1e-6):
            break
        out = new
    return out
