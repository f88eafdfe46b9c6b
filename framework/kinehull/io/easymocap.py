"""EasyMocap capture layout.

intri.yml            names, K_<cam> (3x3), dist_<cam> (1x5)
extri.yml            R_<cam> (3x1 Rodrigues) or Rot_<cam> (3x3), T_<cam> (3x1, metres); X_cam = R X + T
images/<cam>/<frame>.jpg|png
masks/<cam>/<frame>.png
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from kinehull.geometry.camera import Camera

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class CaptureError(ValueError):
    """A capture on disk is malformed; the message names the file, camera or frame."""


def _read_matrix(fs: cv2.FileStorage, key: str, path: Path) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty():
        raise CaptureError(f"{path}: missing '{key}'")
    mat = node.mat()
    if mat is None:
        raise CaptureError(f"{path}: '{key}' is not a matrix")
    return np.asarray(mat, dtype=np.float64)


def _read_names(fs: cv2.FileStorage, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq():
        raise CaptureError(f"{path}: missing the 'names' list of cameras")
    return [node.at(i).string() or str(int(node.at(i).real())) for i in range(node.size())]


def _open(path: Path) -> cv2.FileStorage:
    if not path.is_file():
        raise CaptureError(f"{path}: file not found")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise CaptureError(f"{path}: not a readable OpenCV YAML file")
    return fs


def read_calibration(root: Path, image_sizes: dict[str, tuple[int, int]] | None = None) -> list[Camera]:
    """Cameras from ``root/intri.yml`` and ``root/extri.yml``.

    image_sizes: per camera ``(width, height)``; read from the first image of each camera if absent.
    """
    root = Path(root)
    intri_path, extri_path = root / "intri.yml", root / "extri.yml"
    intri, extri = _open(intri_path), _open(extri_path)
    names = _read_names(intri, intri_path)
    cameras = []
    for name in names:
        K = _read_matrix(intri, f"K_{name}", intri_path)
        dist_node = intri.getNode(f"dist_{name}")
        dist = np.zeros(5) if dist_node.empty() else np.asarray(dist_node.mat(), dtype=np.float64).ravel()[:5]
        if not extri.getNode(f"Rot_{name}").empty():
            R = _read_matrix(extri, f"Rot_{name}", extri_path)
        else:
            R = cv2.Rodrigues(_read_matrix(extri, f"R_{name}", extri_path))[0]
        T = _read_matrix(extri, f"T_{name}", extri_path).ravel()
        if image_sizes is not None and name in image_sizes:
            width, height = image_sizes[name]
        else:
            first = first_image(root, name)
            img = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise CaptureError(f"{first}: unreadable image")
            height, width = img.shape[:2]
        try:
            cameras.append(Camera(name, int(width), int(height), K, R, T, dist))
        except ValueError as exc:
            raise CaptureError(f"{root}: {exc}") from exc
    return cameras


def _image_files(folder: Path) -> dict[str, Path]:
    return (
        {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES} if folder.is_dir() else {}
    )


def first_image(root: Path, camera: str) -> Path:
    files = _image_files(Path(root) / "images" / camera)
    if not files:
        raise CaptureError(f"{Path(root) / 'images' / camera}: camera {camera!r} has no images")
    return next(iter(files.values()))


def list_frames(root: Path, cameras: list[str], skip_incomplete: bool = False) -> tuple[list[str], list[str]]:
    """Frame names present for every camera, in both images/ and masks/, sorted; and the frames
    skipped because some camera lacks them.

    Without ``skip_incomplete``, raises CaptureError naming the camera and frames where one camera
    lacks frames the others have.
    """
    root = Path(root)
    per_camera = {}
    for cam in cameras:
        images = set(_image_files(root / "images" / cam))
        masks = set(_image_files(root / "masks" / cam))
        if not images:
            raise CaptureError(f"{root / 'images' / cam}: camera {cam!r} has no images")
        if not masks:
            raise CaptureError(f"{root / 'masks' / cam}: camera {cam!r} has no masks")
        per_camera[cam] = images & masks
    union = set().union(*per_camera.values())
    complete = set.intersection(*per_camera.values())
    if not skip_incomplete:
        for cam, frames in per_camera.items():
            missing = sorted(union - frames)
            if missing:
                shown = ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else "")
                raise CaptureError(
                    f"{root}: camera {cam!r} lacks image or mask for frame(s) {shown} "
                    "(the source's skip_incomplete = true drops such frames)"
                )
    return sorted(complete), sorted(union - complete)


def frame_path(root: Path, kind: str, camera: str, frame: str) -> Path:
    """Path of ``kind`` ('images' or 'masks') for one camera and frame, whatever its suffix."""
    folder = Path(root) / kind / camera
    for suffix in IMAGE_SUFFIXES:
        p = folder / f"{frame}{suffix}"
        if p.is_file():
            return p
    raise CaptureError(f"{folder}: no {kind[:-1]} for frame {frame!r} of camera {camera!r}")


def read_view(root: Path, camera: Camera, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Colour image (H, W, 3) uint8 RGB and silhouette (H, W) bool of one camera at one frame."""
    img_path = frame_path(root, "images", camera.name, frame)
    mask_path = frame_path(root, "masks", camera.name, frame)
    img = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
    if img is None:
        raise CaptureError(f"{img_path}: unreadable image")
    mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise CaptureError(f"{mask_path}: unreadable mask")
    for label, arr, path in (("image", img, img_path), ("mask", mask, mask_path)):
        if arr.shape[:2] != (camera.height, camera.width):
            raise CaptureError(
                f"{path}: {label} is {arr.shape[1]}x{arr.shape[0]}, camera {camera.name!r} "
                f"is calibrated for {camera.width}x{camera.height}"
            )
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), mask > 127


def write_calibration(root: Path, cameras: list[Camera]) -> None:
    """Write ``intri.yml`` and ``extri.yml`` (both R_ Rodrigues and Rot_ matrices)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for fname, writer in (("intri.yml", _write_intri), ("extri.yml", _write_extri)):
        fs = cv2.FileStorage(str(root / fname), cv2.FILE_STORAGE_WRITE)
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for cam in cameras:
            fs.write("", cam.name)
        fs.endWriteStruct()
        for cam in cameras:
            writer(fs, cam)
        fs.release()


def _write_intri(fs: cv2.FileStorage, cam: Camera) -> None:
    fs.write(f"K_{cam.name}", np.ascontiguousarray(cam.K))
    fs.write(f"dist_{cam.name}", cam.dist.reshape(1, 5).copy())


def _write_extri(fs: cv2.FileStorage, cam: Camera) -> None:
    fs.write(f"R_{cam.name}", cv2.Rodrigues(np.ascontiguousarray(cam.R))[0])
    fs.write(f"Rot_{cam.name}", np.ascontiguousarray(cam.R))
    fs.write(f"T_{cam.name}", cam.T.reshape(3, 1).copy())


def write_view(
    root: Path, camera: str, frame: str, image: np.ndarray, mask: np.ndarray, image_ext: str = ".png"
) -> None:
    """Write one camera's colour image (H, W, 3) uint8 RGB and mask (H, W) bool for one frame."""
    root = Path(root)
    for kind, arr, ext in (
        ("images", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), image_ext),
        ("masks", mask.astype(np.uint8) * 255, ".png"),
    ):
        folder = root / kind / camera
        folder.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(folder / f"{frame}{ext}"), arr):
            raise CaptureError(f"{folder / (frame + ext)}: could not write")
