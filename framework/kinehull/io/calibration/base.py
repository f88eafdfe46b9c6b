"""What every calibration reader shares: the size lookup, the checks every camera must pass, and
number formatting that keeps a float exactly through a text file."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinehull.geometry.camera import Camera
from kinehull.io.calibration_checks import camera_problems, rig_problems
from kinehull.io.errors import CalibrationError

#: camera name -> (width, height) of its images, or None where the capture has none: formats that do
#: not store the image size (EasyMocap, Middlebury) ask it.
SizeLookup = Callable[[str], "tuple[int, int] | None"]


def checked(cameras: Sequence[Camera], path: Path, extrinsics: Path | None = None) -> list[Camera]:
    """``cameras`` once they pass ``calibration_checks``; else CalibrationError naming ``path`` (or
    ``extrinsics`` for a pose problem, where the poses live in a file of their own) and the camera."""
    files = {"intrinsics": path, "extrinsics": extrinsics or path}
    if not cameras:
        raise CalibrationError(f"{path}: no cameras in the calibration")
    names = [c.name for c in cameras]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CalibrationError(f"{path}: camera(s) {', '.join(twice)} given twice")
    for cam in cameras:
        for problem in camera_problems(cam):
            raise CalibrationError(f"{files[problem.part]}: {problem.text}")
    for problem in rig_problems(cameras):
        raise CalibrationError(f"{files[problem.part]}: {problem.text}")
    return list(cameras)


def parse_xml(path: Path) -> ET.Element:
    """The root element of an XML calibration file; CalibrationError naming the file otherwise."""
    try:
        return ET.parse(path).getroot()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not XML ({exc})") from None


def number(x: float) -> str:
    """``x`` as text that reads back to the same float64 (shortest round-trip repr)."""
    return repr(float(x))


def numbers(values: np.ndarray, sep: str = " ") -> str:
    return sep.join(number(v) for v in np.asarray(values, dtype=np.float64).ravel())


def plain_pinhole(cam: Camera, path: Path, fmt: str) -> None:
    """Refuse to write a camera ``fmt`` cannot hold: skew (K[0, 1] != 0)."""
    if cam.K[0, 1] != 0:
        raise CalibrationError(
            f"{path}: camera {cam.name!r} has skew K[0,1] = {cam.K[0, 1]:g}, which {fmt} cannot hold"
        )


def projection_gap(a: Sequence[Camera], b: Sequence[Camera], n: int = 9) -> float:
    """Largest pixel distance between where cameras ``a`` and the same-named cameras ``b`` put the
    same points: an n x n x 3 lattice in front of each camera of ``a`` (its view, 1 to 4 units
    deep). Infinite when the names or image sizes differ."""
    by_name = {c.name: c for c in b}
    if sorted(by_name) != sorted(c.name for c in a):
        return float("inf")
    s = np.linspace(-0.4, 0.4, n)
    xy = np.stack(np.meshgrid(s, s), axis=-1).reshape(-1, 2)
    gap = 0.0
    for cam in a:
        other = by_name[cam.name]
        if (cam.width, cam.height) != (other.width, other.height):
            return float("inf")
        half = np.array([cam.width, cam.height]) / (2 * np.diag(cam.K)[:2])  # half the view, normalised
        local = np.concatenate([np.hstack([xy * half * z, np.full((len(xy), 1), z)]) for z in (1.0, 2.0, 4.0)])
        world = (local - cam.T) @ cam.R  # Rᵀ (x_cam - T), row-wise
        gap = max(gap, float(np.abs(cam.project(world) - other.project(world)).max()))
    return gap


def nearest_rotation(R: np.ndarray) -> np.ndarray:
    """(3, 3) -> the nearest rotation (SVD, det +1). A file that stores R as nine printed numbers
    (Middlebury's) is orthonormal only to its printing, ~1e-6; a quaternion or a rotation vector can
    only hold an exact rotation, and the nearest one is the honest choice."""
    u, _, vt = np.linalg.svd(R)
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def exact_rotations(cameras: Sequence[Camera]) -> list[Camera]:
    """The cameras with each R replaced by its ``nearest_rotation``."""
    return [replace(cam, R=nearest_rotation(cam.R)) for cam in cameras]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """q: (4,) (w, x, y, z), any norm -> (3, 3) rotation."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """R: (3, 3) rotation -> (4,) unit (w, x, y, z), w >= 0 (Shepperd: the largest diagonal term
    is divided by, so no branch loses precision). An R orthonormal only to ~1e-6 (printed digits)
    is first made its ``nearest_rotation``, rather than letting the branch pick which of its errors
    to keep."""
    R = nearest_rotation(np.asarray(R, dtype=np.float64))
    t = np.trace(R)
    i = int(np.argmax([t, R[0, 0], R[1, 1], R[2, 2]]))
    if i == 0:
        s = 2 * np.sqrt(1 + t)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2 * np.sqrt(1 + 2 * R[0, 0] - t)
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2 * np.sqrt(1 + 2 * R[1, 1] - t)
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2 * np.sqrt(1 + 2 * R[2, 2] - t)
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    out = np.array(q)
    return out if out[0] >= 0 else -out


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """R: (3, 3) rotation -> (3,) Rodrigues vector, accurate to rounding at every angle (OpenCV's
    ``Rodrigues`` loses ~1e-8 near a half turn, enough to move a projection by 1e-5 px)."""
    q = matrix_to_quaternion(R)
    n = np.linalg.norm(q[1:])
    return q[1:] * (2 * np.arctan2(n, q[0]) / n) if n > 0 else np.zeros(3)


def rotvec_to_matrix(r: np.ndarray) -> np.ndarray:
    """r: (3,) Rodrigues vector -> (3, 3) rotation."""
    r = np.asarray(r, dtype=np.float64)
    angle = np.linalg.norm(r)
    if angle == 0:
        return np.eye(3)
    return quaternion_to_matrix(np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * r / angle]))
