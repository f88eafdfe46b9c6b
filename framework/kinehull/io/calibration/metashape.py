"""Agisoft Metashape camera XML (File > Export > Export Cameras, "Agisoft XML"), e.g. ``cameras.xml``.

``chunk/sensors/sensor``: ``resolution`` (width, height) and ``calibration`` with ``f`` (pixels),
``cx``, ``cy`` (offsets of the principal point from the image centre), ``b1``, ``b2`` (affinity
and skew: fx = f + b1, K[0, 1] = b2), ``k1..k3`` and ``p1``, ``p2``. Metashape's image origin is the
top-left corner of the top-left pixel (pixel centres at +0.5), so OpenCV's cx = w / 2 + cx - 0.5.
Its tangential terms are OpenCV's swapped: Metashape's P1 multiplies (r^2 + 2x^2), which is OpenCV's
p2, and P2 is OpenCV's p1. ``k4`` and ``p3``, ``p4`` must be 0.
``chunk/cameras/camera``: ``label`` (the camera's folder name), ``sensor_id`` and ``transform``
(16 numbers, row-major camera-to-chunk; camera axes as OpenCV's: x right, y down, z forward).
``chunk/transform`` (optional): chunk-to-world ``rotation`` (9), ``translation`` (3), ``scale``:
X_world = scale R X_chunk + t. World units are the project's (metres once it is referenced).
A camera without ``transform`` (not aligned) is an error.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kinehull.geometry.camera import Camera
from kinehull.io.calibration.base import SizeLookup, checked, exact_rotations, number, numbers, parse_xml
from kinehull.io.errors import CalibrationError

NAME = "metashape"
FILE_NAME = "cameras.xml"
PIXEL_CENTRE = 0.5
_TERMS = ("f", "cx", "cy", "b1", "b2", "k1", "k2", "k3", "k4", "p1", "p2", "p3", "p4")


def find(root: Path) -> Path | None:
    for path in sorted(Path(root).glob("*.xml")):
        try:
            with open(path, "rb") as f:
                head = f.read(4096)
        except OSError:
            continue
        if b"<document" in head and b"<chunk" in head:
            return path
    return None


def matches(path: Path) -> bool:
    return path.suffix == ".xml"


def _floats(text: str | None, n: int, where: str) -> np.ndarray:
    try:
        values = np.array((text or "").split(), dtype=np.float64)
    except ValueError:
        raise CalibrationError(f"{where}: {text!r} is not a list of numbers") from None
    if values.size != n:
        raise CalibrationError(f"{where}: {values.size} numbers, expected {n}")
    return values


def _sensor(tag: ET.Element, path: Path) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(width, height, K, dist) of one <sensor>."""
    where = f"{path}: sensor {tag.attrib.get('id')!r} ({tag.attrib.get('label', '')})"
    calib = tag.find("calibration")
    res = (calib if calib is not None and calib.find("resolution") is not None else tag).find("resolution")
    if calib is None or res is None:
        raise CalibrationError(f"{where}: no <calibration> with a <resolution>")
    try:
        w, h = int(res.attrib["width"]), int(res.attrib["height"])
    except (KeyError, ValueError):
        raise CalibrationError(f"{where}: <resolution> needs integer width and height") from None
    c = {k: float(_floats(calib.findtext(k, "0"), 1, f"{where}: <{k}>")[0]) for k in _TERMS}
    if calib.find("f") is None:
        raise CalibrationError(f"{where}: the calibration has no <f>")
    for k in ("k4", "p3", "p4"):
        if c[k] != 0:
            raise CalibrationError(f"{where}: {k} = {c[k]:g}; kinehull models only k1 k2 k3 p1 p2")
    K = np.array(
        [
            [c["f"] + c["b1"], c["b2"], w / 2 + c["cx"] - PIXEL_CENTRE],
            [0, c["f"], h / 2 + c["cy"] - PIXEL_CENTRE],
            [0, 0, 1],
        ]
    )
    return w, h, K, np.array([c["k1"], c["k2"], c["p2"], c["p1"], c["k3"]])


def _chunk_transform(chunk: ET.Element, path: Path) -> np.ndarray:
    """(4, 4) chunk-to-world similarity (identity when the chunk has none)."""
    tag = chunk.find("transform")
    out = np.eye(4)
    if tag is None:
        return out
    where = f"{path}: chunk transform"
    R = (
        _floats(tag.findtext("rotation"), 9, f"{where} <rotation>").reshape(3, 3)
        if tag.find("rotation") is not None
        else np.eye(3)
    )
    t = (
        _floats(tag.findtext("translation"), 3, f"{where} <translation>")
        if tag.find("translation") is not None
        else np.zeros(3)
    )
    s = float(_floats(tag.findtext("scale"), 1, f"{where} <scale>")[0]) if tag.find("scale") is not None else 1.0
    out[:3, :3], out[:3, 3] = s * R, t
    return out


def read(path: Path, sizes: SizeLookup | None = None) -> list[Camera]:
    """The cameras of a Metashape XML export (its first chunk), named by label, checked."""
    path = Path(path)
    doc = parse_xml(path)
    chunk = doc if doc.tag == "chunk" else doc.find("chunk")
    if chunk is None:
        raise CalibrationError(f"{path}: no <chunk> (not a Metashape camera export?)")
    sensors = {s.attrib.get("id"): s for s in chunk.findall("sensors/sensor")}
    to_world = _chunk_transform(chunk, path)
    cameras = []
    for tag in chunk.iter("camera"):
        label = tag.attrib.get("label", tag.attrib.get("id", ""))
        where = f"{path}: camera {label!r}"
        if tag.find("transform") is None:
            raise CalibrationError(f"{where}: no <transform> (the camera is not aligned)")
        if tag.attrib.get("sensor_id") not in sensors:
            raise CalibrationError(f"{where}: sensor_id {tag.attrib.get('sensor_id')!r} is not among the <sensors>")
        w, h, K, dist = _sensor(sensors[tag.attrib["sensor_id"]], path)
        to_chunk = _floats(tag.findtext("transform"), 16, f"{where} <transform>").reshape(4, 4)
        M = to_world @ to_chunk
        centre, rot = M[:3, 3], M[:3, :3]
        rot = rot / np.cbrt(np.linalg.det(rot)) if np.linalg.det(rot) > 0 else rot  # the chunk's scale
        R = rot.T
        cameras.append(Camera(label, w, h, K, R, -R @ centre, dist))
    return checked(cameras, path)


def write(root: Path, cameras: Sequence[Camera]) -> list[Path]:
    """Write ``root/cameras.xml``: one sensor per camera, camera-to-world transforms, no chunk transform."""
    path = Path(root) / FILE_NAME
    doc = ET.Element("document", {"version": "1.5.0"})
    chunk = ET.SubElement(doc, "chunk", {"label": "kinehull", "enabled": "true"})
    sensors = ET.SubElement(chunk, "sensors", {"next_id": str(len(cameras))})
    tags = ET.SubElement(chunk, "cameras", {"next_id": str(len(cameras))})
    for i, cam in enumerate(exact_rotations(cameras)):
        sensor = ET.SubElement(sensors, "sensor", {"id": str(i), "label": cam.name, "type": "frame"})
        size = {"width": str(cam.width), "height": str(cam.height)}
        ET.SubElement(sensor, "resolution", size)
        calib = ET.SubElement(sensor, "calibration", {"type": "frame", "class": "adjusted"})
        ET.SubElement(calib, "resolution", size)
        k1, k2, p1, p2, k3 = cam.dist
        terms = {
            "f": cam.K[1, 1],
            "cx": cam.K[0, 2] + PIXEL_CENTRE - cam.width / 2,
            "cy": cam.K[1, 2] + PIXEL_CENTRE - cam.height / 2,
            "b1": cam.K[0, 0] - cam.K[1, 1],
            "b2": cam.K[0, 1],
            "k1": k1,
            "k2": k2,
            "k3": k3,
            "p1": p2,
            "p2": p1,
        }
        for k, v in terms.items():
            ET.SubElement(calib, k).text = number(v)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = cam.R.T, cam.center
        tag = ET.SubElement(tags, "camera", {"id": str(i), "sensor_id": str(i), "label": cam.name})
        ET.SubElement(tag, "transform").text = numbers(M)
    ET.indent(doc)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(doc).write(path, encoding="UTF-8", xml_declaration=True)
    return [path]
