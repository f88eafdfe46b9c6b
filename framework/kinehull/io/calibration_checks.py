"""Sanity checks of a calibration, run once where a capture enters: a camera that is not a
camera (NaN, a singular K, an R that is not a rotation, a lens model that folds the image) or
a rig whose cameras do not look at one place is reported before any stage trusts it.

Pure functions on ``Camera`` objects; each problem says which part of the calibration is wrong
(``intrinsics`` or ``extrinsics``) so a reader can name the file it came from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from kinehull.geometry.camera import Camera, distort, undistort

#: max |RᵀR - I| and |det R - 1| accepted for a rotation (text files keep 6+ digits).
ROTATION_TOL = 1e-4
#: The principal point may lie this far outside the image, as a fraction of its size.
PRINCIPAL_POINT_MARGIN = 0.25
#: Largest pixel error of the undistort -> distort round trip inside the image.
ROUND_TRIP_PX = 0.5


@dataclass(frozen=True)
class Problem:
    """part: which half of the calibration is wrong; text: what, naming the camera."""

    part: Literal["intrinsics", "extrinsics"]
    text: str


def camera_problems(cam: Camera) -> list[Problem]:
    """What is wrong with one camera's calibration (empty when nothing is)."""
    out = []
    for attr, part in (("K", "intrinsics"), ("dist", "intrinsics"), ("R", "extrinsics"), ("T", "extrinsics")):
        if not np.all(np.isfinite(getattr(cam, attr))):
            out.append(Problem(part, f"camera {cam.name!r}: {attr} holds NaN or infinity"))  # type: ignore[arg-type]
    if out:
        return out
    out += _intrinsic_problems(cam)
    R = cam.R
    if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOL or abs(np.linalg.det(R) - 1) > ROTATION_TOL:
        out.append(
            Problem(
                "extrinsics",
                f"camera {cam.name!r}: R is not a rotation (|RᵀR - I| = {np.abs(R.T @ R - np.eye(3)).max():.2g}, "
                f"det = {np.linalg.det(R):.4g}); a mirrored or scaled R is no camera pose",
            )
        )
    return out


def _intrinsic_problems(cam: Camera) -> list[Problem]:
    K = cam.K
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    name = f"camera {cam.name!r}"
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 0:
        return [Problem("intrinsics", f"{name}: K's last row must be [0 0 1] and K[1,0] zero, got {K.tolist()}")]
    if fx <= 0 or fy <= 0:
        return [Problem("intrinsics", f"{name}: focal lengths must be positive, got fx={fx:g}, fy={fy:g}")]
    out = []
    mx, my = PRINCIPAL_POINT_MARGIN * cam.width, PRINCIPAL_POINT_MARGIN * cam.height
    if not (-mx <= cx <= cam.width + mx and -my <= cy <= cam.height + my):
        out.append(
            Problem(
                "intrinsics",
                f"{name}: principal point ({cx:g}, {cy:g}) is far outside its {cam.width}x{cam.height} image "
                "(K for another image size, or rows and columns swapped?)",
            )
        )
    if cam.has_distortion:
        err = distortion_round_trip_px(cam)
        if not err <= ROUND_TRIP_PX:
            out.append(
                Problem(
                    "intrinsics",
                    f"{name}: distortion {cam.dist.tolist()} folds the image (undistorting and distorting "
                    f"again misses by {err:.3g} px inside the image)",
                )
            )
    return out


def distortion_round_trip_px(cam: Camera, n: int = 24) -> float:
    """Largest pixel error of undistorting a grid over the image (borders included) and
    distorting it back; infinite where the lens model folds there (its Jacobian turns over), as
    a model that is not one-to-one inside the image cannot be undone."""
    u = np.linspace(0, cam.width - 1, n)
    v = np.linspace(0, cam.height - 1, n)
    pixels = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    guess = cv2.undistortPoints(pixels[:, None, :], cam.K, cam.dist).reshape(-1, 2)
    with np.errstate(all="ignore"):
        norm = undistort(guess, pixels, cam.K, cam.dist, steps=8)
        back = distort(norm, cam.dist) @ cam.K[:2, :2].T + cam.K[:2, 2]
        err = np.linalg.norm(back - pixels, axis=1)
        eps = 1e-6
        dx = (distort(norm + [eps, 0], cam.dist) - distort(norm - [eps, 0], cam.dist)) / (2 * eps)
        dy = (distort(norm + [0, eps], cam.dist) - distort(norm - [0, eps], cam.dist)) / (2 * eps)
        folded = dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0] <= 0
    if not np.all(np.isfinite(err)) or folded.any():
        return float("inf")
    return float(err.max())


def rig_problems(cameras: Sequence[Camera]) -> list[Problem]:
    """Cameras that cannot see the capture volume: the point nearest every optical axis (where a
    rig looks) lies behind them or outside their image. Needs three cameras or more whose axes
    are not all parallel; otherwise nothing is said."""
    if len(cameras) < 3:
        return []
    centres = np.stack([c.center for c in cameras])
    axes = np.stack([c.R[2] for c in cameras])  # each camera's viewing direction, world
    # Least squares point nearest all lines centre + s * axis: sum_i (I - a_i a_iᵀ)(p - c_i) = 0.
    P = np.eye(3)[None] - axes[:, :, None] * axes[:, None, :]
    A, b = P.sum(axis=0), np.einsum("nij,nj->i", P, centres)
    if np.linalg.cond(A) > 1e6:
        return []
    target = np.linalg.solve(A, b)
    out = []
    for cam in cameras:
        depth = float(cam.depth(target[None])[0])
        uv = cam.project(target[None])
        if depth <= 0 or not cam.in_image(uv, margin=-0.25 * max(cam.width, cam.height))[0]:
            where = "behind it" if depth <= 0 else f"at pixel ({uv[0, 0]:.0f}, {uv[0, 1]:.0f}), outside its image"
            out.append(
                Problem(
                    "extrinsics",
                    f"camera {cam.name!r} does not see the capture volume: the point the cameras look at, "
                    f"({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f}) m, lies {where} "
                    "(an inverted pose, world-to-camera given as camera-to-world?)",
                )
            )
    return out
