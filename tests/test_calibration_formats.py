"""Calibration formats: each read against a hand-written file whose projection is worked out by
hand, round trips of a distorted studio rig through every format to 1e-6 px, the real Qualisys file
of the Pose2Sim demo, bad files, and the same hull from a capture in every format."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from kinehull.geometry.camera import Camera
from kinehull.io import calibration
from kinehull.io.calibration.base import projection_gap, quaternion_to_matrix
from kinehull.io.errors import CalibrationError
from kinehull_plugins.studio.rig import ring_rig

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "multiview"
QCA = SHARED / "pose2sim_demo_singleperson" / "calibration" / "Calib.qca.txt"

# The hand-checked camera: at C = (4, 0, 0) looking down world -X with world Z up, so its right is
# world +Y and its down is world -Z: R's rows are those axes, R = [[0 1 0], [0 0 -1], [-1 0 0]],
# T = -R C = (0, 0, 4). f = 800 px, principal point (320, 240) in OpenCV's convention (pixel
# centres at integers), 640 x 480. R is a turn of 120 degrees about (1, 1, -1)/sqrt(3): Rodrigues
# vector (1, 1, -1) 2pi/(3 sqrt 3); quaternion (w x y z) = (cos 60, sin 60 (1, 1, -1)/sqrt 3) = (.5 .5 .5 -.5).
POINT = np.array([[0.0, 0.5, 1.0]])
# x_cam = R P + T = (0.5, -1, 4): normalised (0.125, -0.25), r^2 = 0.078125.
PINHOLE_UV = (420.0, 40.0)  # 800 * (0.125, -0.25) + (320, 240)
# k1 = -0.1: radial factor 1 - 0.0078125 = 0.9921875.
K1_UV = (320 + 800 * 0.125 * 0.9921875, 240 - 800 * 0.25 * 0.9921875)  # (419.21875, 41.5625)
# ... and OpenCV p1 = 0.01: x += 2 p1 x y = -0.000625, y += p1 (r^2 + 2 y^2) = 0.00203125.
K1_P1_UV = (
    320 + 800 * (0.124023437 - 0.000625 + 0.5e-9),
    240 + 800 * (-0.248046875 + 0.00203125),
)  # (418.71875, 43.1875)
ROTVEC = np.array([1.0, 1.0, -1.0]) * 2 * np.pi / (3 * np.sqrt(3))


def _check(cameras: list[Camera], uv: tuple[float, float], name: str = "cam0") -> None:
    (cam,) = cameras
    assert cam.name == name and (cam.width, cam.height) == (640, 480)
    assert np.allclose(cam.center, [4, 0, 0], atol=1e-12)
    assert np.abs(cam.project(POINT)[0] - uv).max() < 1e-9


def test_hand_point_values_are_exact():
    assert K1_UV == (419.21875, 41.5625)
    assert np.allclose(K1_P1_UV, (418.71875, 43.1875), atol=1e-6)
    R = cv2.Rodrigues(ROTVEC)[0]
    assert np.allclose(R, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-15)
    assert np.allclose(quaternion_to_matrix([0.5, 0.5, 0.5, -0.5]), R, atol=1e-15)


def test_easymocap_hand_file(tmp_path):
    (tmp_path / "intri.yml").write_text(
        "%YAML:1.0\n---\nnames:\n  - cam0\nK_cam0: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
        "  data: [800., 0., 320., 0., 800., 240., 0., 0., 1.]\n"
        "dist_cam0: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [-0.1, 0., 0.01, 0., 0.]\n"
        "W_cam0: 640\nH_cam0: 480\n"
    )
    (tmp_path / "extri.yml").write_text(
        "%YAML:1.0\n---\nRot_cam0: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
        "  data: [0., 1., 0., 0., 0., -1., -1., 0., 0.]\n"
        "T_cam0: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [0., 0., 4.]\n"
    )
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "easymocap"
    _check(list(calib.cameras), K1_P1_UV)


def test_pose2sim_hand_file(tmp_path):
    (tmp_path / "calibration").mkdir()
    a = float(ROTVEC[0])
    (tmp_path / "calibration" / "Calib_scene.toml").write_text(
        f'[int_cam0_img]\nname = "cam0"\nsize = [ 640.0, 480.0]\n'
        "matrix = [ [ 800.0, 0.0, 320.0], [ 0.0, 800.0, 240.0], [ 0.0, 0.0, 1.0]]\n"
        f"distortions = [ -0.1, 0.0, 0.01, 0.0]\nrotation = [ {a!r}, {a!r}, {-a!r}]\n"
        "translation = [ 0.0, 0.0, 4.0]\nfisheye = false\n\n[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "pose2sim"
    _check(list(calib.cameras), K1_P1_UV)


COLMAP_MODELS = {
    "PINHOLE": ("800 800 320.5 240.5", PINHOLE_UV),
    "SIMPLE_PINHOLE": ("800 320.5 240.5", PINHOLE_UV),
    "SIMPLE_RADIAL": ("800 320.5 240.5 -0.1", K1_UV),
    "RADIAL": ("800 320.5 240.5 -0.1 0", K1_UV),
    "OPENCV": ("800 800 320.5 240.5 -0.1 0 0.01 0", K1_P1_UV),
}


@pytest.mark.parametrize("model", sorted(COLMAP_MODELS))
@pytest.mark.parametrize("image", ["cam0/frame_0001.jpg", "cam0.png"])
def test_colmap_hand_text(tmp_path, model, image):
    """COLMAP's principal point is 320.5 where OpenCV's is 320: its pixel centres sit at +0.5."""
    folder = tmp_path / "sparse" / "0"
    folder.mkdir(parents=True)
    params, uv = COLMAP_MODELS[model]
    (folder / "cameras.txt").write_text(f"# Camera list\n7 {model} 640 480 {params}\n")
    (folder / "images.txt").write_text(f"# Image list\n3 0.5 0.5 0.5 -0.5 0 0 4 7 {image}\n\n")
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "colmap" and calib.path == folder / "cameras.txt"
    _check(list(calib.cameras), uv)


def _colmap_binary(folder: Path, model_id: int, params: list[float], image: str = "cam0/a.png") -> None:
    folder.mkdir(parents=True, exist_ok=True)
    cams = struct.pack("<Q", 1) + struct.pack(f"<iiQQ{len(params)}d", 7, model_id, 640, 480, *params)
    point = struct.pack("<ddq", 1.0, 2.0, -1)
    imgs = struct.pack("<Q", 1) + struct.pack("<I7di", 3, 0.5, 0.5, 0.5, -0.5, 0, 0, 4, 7) + image.encode() + b"\0"
    (folder / "cameras.bin").write_bytes(cams)
    (folder / "images.bin").write_bytes(imgs + struct.pack("<Q", 1) + point)


def test_colmap_hand_binary(tmp_path):
    _colmap_binary(tmp_path / "sparse", 4, [800, 800, 320.5, 240.5, -0.1, 0, 0.01, 0])
    calib = calibration.read_calibration(tmp_path)
    assert calib.path == tmp_path / "sparse" / "cameras.bin"
    _check(list(calib.cameras), K1_P1_UV)


def test_metashape_hand_file(tmp_path):
    """Metashape: cx, cy offsets from the image centre in a pixel-corner frame, P1/P2 swapped
    against OpenCV, camera-to-chunk transforms under a chunk similarity (scale 2, shift (1, 0, 0):
    the camera sits at (1.5, 0, 0) in the chunk)."""
    (tmp_path / "cameras.xml").write_text(
        """<?xml version="1.0" encoding="UTF-8"?>
<document version="1.5.0"><chunk label="Chunk 1" enabled="true">
 <sensors next_id="1"><sensor id="0" label="unknown" type="frame"><resolution width="640" height="480"/>
  <calibration type="frame" class="adjusted"><resolution width="640" height="480"/>
   <f>800</f><cx>0.5</cx><cy>0.5</cy><k1>-0.1</k1><p2>0.01</p2></calibration></sensor></sensors>
 <cameras next_id="1"><camera id="0" sensor_id="0" label="cam0">
  <transform>0 0 -1 1.5  1 0 0 0  0 -1 0 0  0 0 0 1</transform></camera></cameras>
 <transform><rotation>1 0 0 0 1 0 0 0 1</rotation><translation>1 0 0</translation><scale>2</scale></transform>
</chunk></document>
"""
    )
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "metashape"
    _check(list(calib.cameras), K1_P1_UV)


def test_qualisys_hand_file(tmp_path):
    """Qualisys: 1/64 pixel units, camera position in mm, M = diag(1, -1, -1) R."""
    (tmp_path / "calibration").mkdir()
    (tmp_path / "calibration" / "x.qca.txt").write_text(
        """<?xml version='1.0' encoding='ASCII'?>
<calibration><cameras>
 <camera active="1" model="none" serial="cam0" viewrotation="0">
  <fov_video bottom="479" left="0" right="639" top="0"/>
  <transform r11="0" r12="1" r13="0" r21="0" r22="0" r23="1" r31="1" r32="0" r33="0" x="4000" y="0" z="0"/>
  <intrinsic centerPointU="20480" centerPointV="15360" focalLengthU="51200" focalLengthV="51200"
   radialDistortion1="-6.4" radialDistortion2="0" radialDistortion3="0" skew="0"
   tangentalDistortion1="0.64" tangentalDistortion2="0"/>
 </camera>
 <camera active="1" model="Miqus" serial="marker1"/>
</cameras></calibration>
"""
    )
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "qualisys"
    _check(list(calib.cameras), K1_P1_UV)  # the marker camera (not a video model) is left out


def test_middlebury_hand_file(tmp_path):
    (tmp_path / "x_par.txt").write_text("1\ncam0.png 800 0 320 0 800 240 0 0 1 0 1 0 0 0 -1 -1 0 0 0 0 4\n")
    cv2.imwrite(str(tmp_path / "cam0.png"), np.zeros((480, 640), np.uint8))
    calib = calibration.read_calibration(tmp_path)
    assert calib.format == "middlebury"
    _check(list(calib.cameras), PINHOLE_UV)


@pytest.fixture(scope="module")
def rig() -> list[Camera]:
    """A distorted studio rig (radial and tangential terms, fx != fy)."""
    cams = ring_rig(5, 160, 120, distortion=np.array([-0.12, 0.03, 0.001, -0.0015, 0.0]))
    return [Camera(c.name, c.width, c.height, c.K * [[1.002], [1], [1]], c.R, c.T, c.dist) for c in cams]


ROUND_TRIPS = [
    ("easymocap", False),
    ("pose2sim", False),
    ("colmap", False),
    ("colmap", True),
    ("metashape", False),
    ("qualisys", False),
    ("middlebury", False),
]


@pytest.mark.parametrize(("fmt", "binary"), ROUND_TRIPS)
def test_round_trip(tmp_path, rig, fmt, binary):
    cams = rig if fmt != "middlebury" else [Camera(c.name, c.width, c.height, c.K, c.R, c.T) for c in rig]
    calibration.write_calibration(tmp_path, cams, fmt, binary=binary)
    sizes = {c.name: (c.width, c.height) for c in cams}
    back = calibration.read_calibration(tmp_path, "auto", sizes.get)
    assert back.format == fmt and [c.name for c in back.cameras] == [c.name for c in cams]
    assert projection_gap(cams, back.cameras) < 1e-6
    assert all(np.allclose(a.dist, b.dist, rtol=0, atol=1e-15) for a, b in zip(cams, back.cameras))
    # ... and on through every other writable format, back to the first.
    again = tmp_path / "again"
    for other, _ in ROUND_TRIPS:
        if other != "middlebury" or fmt == "middlebury":
            calibration.write_calibration(again / other, back.cameras, other)
            back = calibration.read_calibration(again / other, other, sizes.get)
    assert projection_gap(cams, back.cameras) < 1e-6


def test_writers_refuse_what_the_format_cannot_hold(tmp_path, rig):
    with pytest.raises(CalibrationError, match="lens distortion, which the Middlebury format cannot hold"):
        calibration.write_calibration(tmp_path, rig, "middlebury")
    k3 = [Camera(c.name, c.width, c.height, c.K, c.R, c.T, [0, 0, 0, 0, 0.01]) for c in rig]
    with pytest.raises(CalibrationError, match="k3 = 0.01, which no COLMAP model"):
        calibration.write_calibration(tmp_path, k3, "colmap")
    with pytest.raises(CalibrationError, match="only COLMAP has a binary form"):
        calibration.write_calibration(tmp_path, rig, "pose2sim", binary=True)


@pytest.mark.skipif(not QCA.is_file(), reason=f"{QCA} is absent")
def test_real_qualisys_file_of_the_pose2sim_demo():
    calib = calibration.read_calibration(QCA.parent.parent)
    cams = calib.cameras
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"]
    assert all((c.width, c.height) == (1088, 1920) for c in cams)
    assert all(1673 < c.K[0, 0] < 1682 and 513 < c.K[0, 2] < 541 and 948 < c.K[1, 2] < 965 for c in cams)
    heights = [c.center[2] for c in cams]
    assert min(heights) > 1.68 and max(heights) < 2.1  # z up, metres
    assert all(3.0 < np.linalg.norm(c.center) < 4.5 for c in cams)  # 3.06 .. 4.44 m from the origin
    assert all(c.R[2] @ -c.center > 0 for c in cams)  # every camera looks toward the origin
    # The file was written by Pose2Sim's calib_toml_to_qca from a TOML with 8-decimal rotation and
    # translation vectors: reading it the other way gives those round values back (to 1e-12), which
    # only the exact inverse of Pose2Sim's conventions does.
    for c in cams:
        rt = np.concatenate([cv2.Rodrigues(np.ascontiguousarray(c.R))[0].ravel(), c.T])
        assert np.abs(rt * 1e8 - np.round(rt * 1e8)).max() < 1e-4


@pytest.mark.skipif(not QCA.is_file(), reason=f"{QCA} is absent")
@pytest.mark.parametrize("fmt", ["easymocap", "pose2sim", "colmap", "metashape", "qualisys"])
def test_real_qualisys_file_converts_to_every_format(tmp_path, fmt):
    cams = calibration.read_calibration(QCA).cameras
    calibration.write_calibration(tmp_path, cams, fmt)
    assert projection_gap(cams, calibration.read_calibration(tmp_path).cameras) < 1e-6


# ---- bad files -------------------------------------------------------------------------------


def _write_colmap_text(folder: Path, cameras: str, images: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(cameras)
    (folder / "images.txt").write_text(images)


POSE = "0.5 0.5 0.5 -0.5 0 0 4"


@pytest.mark.parametrize(
    ("cameras", "images", "message"),
    [
        (
            "1 FULL_OPENCV 640 480 1 2 3 4 5 6 7 8 9 10 11 12\n",
            f"1 {POSE} 1 a.png\n",
            "line 1: camera model FULL_OPENCV is not one",
        ),
        ("1 PINHOLE 640 480 800 800 320\n", f"1 {POSE} 1 a.png\n", "line 1: PINHOLE takes 4 parameters, got 3"),
        ("1 PINHOLE 640\n", f"1 {POSE} 1 a.png\n", "cameras.txt: line 1: expected CAMERA_ID MODEL"),
        ("1 PINHOLE 640 480 800 800 320 240\n", "1 0.5 0.5 0.5\n", "images.txt: line 1: expected IMAGE_ID"),
        ("1 PINHOLE 640 480 800 800 320 240\n", f"1 {POSE} 2 a.png\n", "image 'a.png' has camera id 2, not in"),
        (
            "1 PINHOLE 640 480 800 800 320 240\n",
            f"1 {POSE} 1 c/a.png\n\n2 {POSE} 1 c/b.png\n\n",
            "images 'c/a.png' and 'c/b.png' are both of camera 'c'",
        ),
    ],
)
def test_bad_colmap_text(tmp_path, cameras, images, message):
    _write_colmap_text(tmp_path / "sparse", cameras, images)
    with pytest.raises(CalibrationError, match=message):
        calibration.read_calibration(tmp_path)


def test_bad_colmap_binary(tmp_path):
    _colmap_binary(tmp_path / "sparse", 6, [1.0] * 12)
    with pytest.raises(CalibrationError, match=r"cameras.bin: camera 0 \(id 7\): camera model FULL_OPENCV"):
        calibration.read_calibration(tmp_path)
    _colmap_binary(tmp_path / "sparse", 1, [800, 800, 320.5, 240.5])
    data = (tmp_path / "sparse" / "images.bin").read_bytes()
    (tmp_path / "sparse" / "images.bin").write_bytes(data[:-30])
    with pytest.raises(CalibrationError, match="images.bin: truncated at byte"):
        calibration.read_calibration(tmp_path)
    (tmp_path / "sparse" / "images.bin").unlink()
    with pytest.raises(CalibrationError, match="images.bin: file not found"):
        calibration.read_calibration(tmp_path)


TOML_CAMERA = '[c]\nname = "cam0"\nsize = [ 640.0, 480.0]\nmatrix = [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[c\nname = 1\n", r"Calib.toml: not TOML \(.*line 1"),
        (TOML_CAMERA + "rotation = [0, 0, 0]\ntranslation = [0, 0, 4]\n", r"camera \[c\]: missing 'distortions'"),
        (
            TOML_CAMERA + "distortions = [0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 4]\n",
            "'distortions' has 2 numbers, expected 4 or 5",
        ),
        (
            TOML_CAMERA + "distortions = [0,0,0,0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 4]\nfisheye = true\n",
            "fisheye = true",
        ),
        (
            TOML_CAMERA.replace("800, 0, 320", "0, 0, 320")
            + "distortions = [0,0,0,0]\nrotation = [0,0,0]\ntranslation = [0,0,4]\n",
            "camera 'cam0': focal lengths must be positive",
        ),
    ],
)
def test_bad_pose2sim(tmp_path, text, message):
    (tmp_path / "Calib.toml").write_text(text)
    with pytest.raises(CalibrationError, match=message):
        calibration.read_calibration(tmp_path)


def test_bad_qualisys_and_metashape(tmp_path):
    (tmp_path / "a.qca.txt").write_text(
        '<calibration><cameras><camera model="none" serial="c1"><fov_video left="0"/></camera></cameras></calibration>'
    )
    with pytest.raises(CalibrationError, match=r"a.qca.txt: camera 'c1': <fov_video> lacks 'top'"):
        calibration.read_calibration(tmp_path)
    (tmp_path / "a.qca.txt").write_text("<calibration><cameras>")
    with pytest.raises(CalibrationError, match=r"a.qca.txt: not XML \(.*line 1"):
        calibration.read_calibration(tmp_path)
    (tmp_path / "a.qca.txt").unlink()
    (tmp_path / "cams.xml").write_text(
        '<document><chunk><sensors><sensor id="0"><resolution width="64" height="48"/><calibration><f>50</f>'
        '</calibration></sensor></sensors><cameras><camera id="0" sensor_id="0" label="cam7"/></cameras>'
        "</chunk></document>"
    )
    with pytest.raises(
        CalibrationError, match=r"cams.xml: camera 'cam7': no <transform> \(the camera is not aligned\)"
    ):
        calibration.read_calibration(tmp_path)


def test_detection_errors(tmp_path):
    with pytest.raises(CalibrationError, match="no calibration found"):
        calibration.read_calibration(tmp_path)
    with pytest.raises(CalibrationError, match="no colmap calibration here"):
        calibration.read_calibration(tmp_path, "colmap")
    with pytest.raises(CalibrationError, match="unknown calibration format 'bundler'"):
        calibration.read_calibration(tmp_path, "bundler")
    cams = ring_rig(3, 64, 48)
    calibration.write_calibration(tmp_path, cams, "easymocap")
    calibration.write_calibration(tmp_path, cams, "pose2sim")
    with pytest.raises(CalibrationError, match=r"several calibrations \(easymocap .*pose2sim"):
        calibration.read_calibration(tmp_path)
    assert calibration.read_calibration(tmp_path, "pose2sim").format == "pose2sim"
    assert calibration.read_calibration(tmp_path / "Calib.toml").format == "pose2sim"
    (tmp_path / "intri.yml").unlink()
    with pytest.raises(CalibrationError, match="intri.yml: file not found"):
        calibration.read_calibration(tmp_path, "easymocap")


def test_anipose_name_and_the_source_parameter_list_every_format(tmp_path):
    from kinehull_plugins.sources.easymocap import EasyMocapParams

    calibration.write_calibration(tmp_path, ring_rig(3, 64, 48), "pose2sim")
    (tmp_path / "Calib.toml").rename(tmp_path / "calibration.toml")  # Anipose's name
    assert calibration.read_calibration(tmp_path).format == "pose2sim"
    choices = EasyMocapParams.model_fields["calibration"].annotation.__args__  # type: ignore[union-attr]
    assert list(choices) == [calibration.AUTO, *calibration.FORMATS]


# ---- rotations printed to a few digits -----------------------------------------------------------


def _middlebury_file(folder: Path, cams: list[Camera], digits: int) -> None:
    """A Middlebury ``*_par.txt`` with R printed to ``digits`` decimals (as the dino's, ~1e-6 off
    orthonormal), and a blank image per camera for its size."""
    folder.mkdir(parents=True)
    lines = [str(len(cams))]
    for c in cams:
        values = [*c.K.ravel(), *np.round(c.R, digits).ravel(), *c.T]
        lines.append(f"{c.name}.png " + " ".join(f"{v:.{max(digits, 6)}f}" for v in values))
        cv2.imwrite(str(folder / f"{c.name}.png"), np.zeros((c.height, c.width), np.uint8))
    (folder / "rig_par.txt").write_text("\n".join(lines) + "\n")


def _long_lenses(rig: list[Camera]) -> list[Camera]:
    """The rig without distortion and with 20x the focal length, as the dino's 3300 px lenses: the
    rounding of a printed rotation shows in pixels."""
    return [Camera(c.name, c.width, c.height, c.K * [[20, 1, 1], [1, 20, 1], [1, 1, 1]], c.R, c.T) for c in rig]


@pytest.mark.parametrize("fmt", ["pose2sim", "colmap", "metashape", "qualisys"])
def test_printed_rotations_convert_to_formats_that_hold_exact_ones(tmp_path, rig, fmt, capsys):
    from kinehull.cli import main

    cams = _long_lenses(rig)
    _middlebury_file(tmp_path / "src", cams, 6)
    assert main(["calib", "convert", str(tmp_path / "src"), str(tmp_path / "out"), "--to", fmt]) == 0
    assert "orthonormal only to their printed digits" in capsys.readouterr().out
    printed = calibration.read_calibration(tmp_path / "src", "middlebury").cameras
    back = calibration.read_calibration(tmp_path / "out", fmt).cameras
    assert 1e-6 < projection_gap(printed, back) < 0.01  # the printed rotations' own rounding, no more


def test_rotations_far_from_exact_are_refused(tmp_path, rig):
    from kinehull.cli import main

    cams = _long_lenses(rig)
    _middlebury_file(tmp_path / "src", cams, 2)
    assert main(["calib", "convert", str(tmp_path / "src"), str(tmp_path / "out"), "--to", "colmap"]) == 2
    assert not (tmp_path / "out").exists()
