"""Qualisys ``.qca.txt`` (XML), read as Pose2Sim reads it (``calibration.py``: ``read_qca`` and
``calib_qca_fun``), in the capture folder or its ``calibration/``.

Per ``<camera serial=...>`` (only video cameras: ``model`` "Miqus Video", "Miqus Video UnderWater"
or "none", in natural order of serial):
- ``fov_video`` left/top/right/bottom: inclusive pixel bounds; size = right - left + 1 by bottom - top + 1.
- ``intrinsic``: focalLengthU/V, centerPointU/V in 1/64 pixel (sensor units); the principal point
  is relative to the sensor, so the image's is centerPoint/64 - left (top); radialDistortion1..2
  and tangentalDistortion1..2 are 64 x OpenCV's k1 k2 p1 p2. radialDistortion3, which Pose2Sim
  ignores, must be 0 (its scale is not known). skew must be 0.
- ``transform``: M = [[r11 r12 r13], [r21 r22 r23], [r31 r32 r33]] and the camera position x y z in
  millimetres; OpenCV's world-to-camera is R = diag(1, -1, -1) M, T = -R (x, y, z) / 1000 (Qualisys
  cameras look down their -z with y up; OpenCV's look down +z with y down).
- ``video_resolution`` ("1080p", "720p", ...), when present, scales the image as Pose2Sim does.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kinehull.geometry.camera import Camera
from kinehull.io.calibration.base import SizeLookup, checked, exact_rotations, number, parse_xml, plain_pinhole
from kinehull.io.errors import CalibrationError

NAME = "qualisys"
FILE_NAME = "Calib.qca.txt"
SUBPIXEL = 64.0
MM = 1000.0
#: Qualisys camera axes to OpenCV's: a half turn about x.
FLIP = np.diag([1.0, -1.0, -1.0])
VIDEO_MODELS = ("Miqus Video", "Miqus Video UnderWater", "none")


def find(root: Path) -> Path | None:
    found = [p for folder in (root, root / "calibration") for p in sorted(Path(folder).glob("*.qca.txt"))]
    if len(found) > 1:
        raise CalibrationError(f"{root}: several Qualisys calibrations ({', '.join(map(str, found))}); keep one")
    return found[0] if found else None


def matches(path: Path) -> bool:
    return path.name.endswith(".qca.txt")


def _natural(s: str) -> list:
    return [int(c) if c.isdigit() else c.lower() for c in re.split(r"(\d+)", s)]


def _attrs(tag: ET.Element, child: str, keys: Sequence[str], where: str) -> dict[str, float]:
    node = tag.find(child)
    if node is None:
        raise CalibrationError(f"{where}: missing <{child}>")
    out = {}
    for k in keys:
        try:
            out[k] = float(node.attrib[k])
        except KeyError:
            raise CalibrationError(f"{where}: <{child}> lacks '{k}'") from None
        except ValueError:
            raise CalibrationError(f"{where}: <{child}> '{k}' = {node.attrib[k]!r} is not a number") from None
    return out


def _camera(tag: ET.Element, path: Path) -> Camera:
    name = tag.attrib.get("serial", "")
    where = f"{path}: camera {name!r}"
    fov = _attrs(tag, "fov_video", ("left", "top", "right", "bottom"), where)
    i = _attrs(tag, "intrinsic", ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV"), where)
    d = _attrs(
        tag,
        "intrinsic",
        ("radialDistortion1", "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2"),
        where,
    )
    extra = {k: float(v) for k, v in tag.find("intrinsic").attrib.items() if k in ("radialDistortion3", "skew")}  # type: ignore[union-attr]
    for k, v in extra.items():
        if v != 0:
            raise CalibrationError(
                f"{where}: {k} = {v:g}; kinehull (like Pose2Sim) reads only radialDistortion1..2, "
                "tangentalDistortion1..2 and no skew"
            )
    t = _attrs(tag, "transform", ("x", "y", "z", *(f"r{a}{b}" for a in "123" for b in "123")), where)
    res = tag.attrib.get("video_resolution")
    scale = 1.0 if res is None else int(res.rstrip("p")) / 1080.0
    width, height = (fov["right"] - fov["left"] + 1) * scale, (fov["bottom"] - fov["top"] + 1) * scale
    if not (width == int(width) and height == int(height) and width >= 1 and height >= 1):
        raise CalibrationError(f"{where}: fov_video gives no image size ({width:g} x {height:g})")
    K = np.array(
        [
            [i["focalLengthU"] / SUBPIXEL * scale, 0, (i["centerPointU"] / SUBPIXEL - fov["left"]) * scale],
            [0, i["focalLengthV"] / SUBPIXEL * scale, (i["centerPointV"] / SUBPIXEL - fov["top"]) * scale],
            [0, 0, 1],
        ]
    )
    dist = (
        np.array(
            [d["radialDistortion1"], d["radialDistortion2"], d["tangentalDistortion1"], d["tangentalDistortion2"], 0]
        )
        / SUBPIXEL
    )
    M = np.array([[t[f"r{a}{b}"] for b in "123"] for a in "123"])
    R = FLIP @ M
    return Camera(name, int(width), int(height), K, R, -R @ (np.array([t["x"], t["y"], t["z"]]) / MM), dist)


def read(path: Path, sizes: SizeLookup | None = None) -> list[Camera]:
    """The video cameras of a ``.qca.txt`` file, in natural order of serial, checked."""
    path = Path(path)
    root = parse_xml(path)
    tags = [t for t in root.findall("cameras/camera") if t.attrib.get("model") in VIDEO_MODELS]
    if not root.findall("cameras/camera"):
        raise CalibrationError(f"{path}: no <cameras><camera> elements (not a Qualisys calibration?)")
    return checked(sorted((_camera(t, path) for t in tags), key=lambda c: _natural(c.name)), path)


def write(root: Path, cameras: Sequence[Camera]) -> list[Path]:
    """Write ``root/Calib.qca.txt`` (the inverse of ``read``; fov left = top = 0, model "none")."""
    path = Path(root) / FILE_NAME
    calibration = ET.Element("calibration", {"source": "kinehull", "type": "regular"})
    ET.SubElement(calibration, "results", {"min-max-diff": "0.", "std-dev": "0."})
    parent = ET.SubElement(calibration, "cameras")
    for cam in exact_rotations(cameras):
        plain_pinhole(cam, path, "a Qualisys calibration")
        if cam.dist[4] != 0:
            raise CalibrationError(
                f"{path}: camera {cam.name!r} has k3 = {cam.dist[4]:g}, which Pose2Sim's reading of Qualisys drops"
            )
        tag = ET.SubElement(parent, "camera", {"active": "1", "model": "none", "serial": cam.name, "viewrotation": "0"})
        fov = {"left": "0", "top": "0", "right": str(cam.width - 1), "bottom": str(cam.height - 1)}
        for kind in ("fov_marker", "fov_marker_max", "fov_video", "fov_video_max"):
            ET.SubElement(tag, kind, fov)
        M = FLIP @ cam.R
        transform = {f"r{a + 1}{b + 1}": number(M[a, b]) for a in range(3) for b in range(3)}
        transform.update(zip("xyz", map(number, cam.center * MM)))
        ET.SubElement(tag, "transform", transform)
        k1, k2, p1, p2, _ = cam.dist * SUBPIXEL
        intrinsic = {
            "focalLengthU": cam.K[0, 0] * SUBPIXEL,
            "focalLengthV": cam.K[1, 1] * SUBPIXEL,
            "centerPointU": cam.K[0, 2] * SUBPIXEL,
            "centerPointV": cam.K[1, 2] * SUBPIXEL,
            "sensorMinU": 0.0,
            "sensorMinV": 0.0,
            "sensorMaxU": (cam.width - 1) * SUBPIXEL,
            "sensorMaxV": (cam.height - 1) * SUBPIXEL,
            "radialDistortion1": k1,
            "radialDistortion2": k2,
            "radialDistortion3": 0.0,
            "tangentalDistortion1": p1,
            "tangentalDistortion2": p2,
            "skew": 0.0,
        }
        ET.SubElement(tag, "intrinsic", {k: number(v) for k, v in intrinsic.items()})
    ET.indent(calibration)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(calibration).write(path, encoding="ascii", xml_declaration=True)
    return [path]
