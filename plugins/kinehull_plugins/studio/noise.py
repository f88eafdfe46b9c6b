"""Capture imperfections, each off by default and seeded.

Mask noise touches only masks, image noise only images, calibration error only the calibration a
user is given (the renderer keeps the true cameras), dropped views only which files exist.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.camera import Camera

# Tags keep the random streams of different effects independent of each other.
_JITTER, _HOLES, _BLOBS, _PIXEL, _COLOUR, _CALIB, _DROP = range(1, 8)


@dataclass(frozen=True)
class NoiseParams:
    """All zero means a perfect capture.

    boundary_jitter_px: std-dev of a smooth random displacement of the silhouette boundary (pixels).
    holes / blobs: count of discs removed from inside / added outside each mask, radius in pixels.
    image_sigma: std-dev of Gaussian pixel noise, grey levels (0..255).
    color_gain / color_offset: std-dev of a per-camera, per-channel gain (relative) and offset (grey levels).
    calib_rotation_deg / calib_translation_m / calib_focal_rel: std-dev of the error added to each
    returned camera's orientation, centre and focal length.
    drop_rate: probability that a camera lacks a frame (no image and no mask written).
    """

    boundary_jitter_px: float = 0.0
    holes: int = 0
    hole_radius_px: float = 3.0
    blobs: int = 0
    blob_radius_px: float = 4.0
    image_sigma: float = 0.0
    color_gain: float = 0.0
    color_offset: float = 0.0
    calib_rotation_deg: float = 0.0
    calib_translation_m: float = 0.0
    calib_focal_rel: float = 0.0
    drop_rate: float = 0.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"noise {name} = {getattr(self, name)} must not be negative")
        if self.drop_rate > 1:
            raise ValueError(f"noise drop_rate = {self.drop_rate} is a probability (0..1)")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _rng(seed: int, tag: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng([seed, 0xC0FFEE, tag, *keys])


def perturb_mask(mask: np.ndarray, params: NoiseParams, seed: int, frame: int, camera: int) -> np.ndarray:
    """mask: (H, W) bool -> (H, W) bool with boundary jitter, holes and blobs applied."""
    out = mask
    H, W = mask.shape
    if params.boundary_jitter_px > 0:
        rng = _rng(seed, _JITTER, frame, camera)
        # A coarse random field, upsampled: neighbouring boundary pixels move together (~8 px scale).
        gh, gw = max(2, H // 8), max(2, W // 8)
        flow = rng.normal(size=(2, gh, gw)).astype(np.float32)
        flow = np.stack([cv2.resize(f, (W, H), interpolation=cv2.INTER_CUBIC) for f in flow])
        flow *= params.boundary_jitter_px / max(float(flow.std()), 1e-6)
        xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        warped = cv2.remap(out.astype(np.float32), xs + flow[0], ys + flow[1], cv2.INTER_LINEAR, borderValue=0.0)
        out = warped > 0.5
    if params.holes > 0 and out.any():
        rng = _rng(seed, _HOLES, frame, camera)
        img = out.astype(np.uint8)
        inside = np.flatnonzero(out)
        for i in rng.choice(inside, size=params.holes):
            cv2.circle(img, (int(i % W), int(i // W)), int(round(params.hole_radius_px)), 0, -1)
        out = img.astype(bool)
    if params.blobs > 0:
        rng = _rng(seed, _BLOBS, frame, camera)
        img = out.astype(np.uint8)
        for x, y in zip(rng.integers(0, W, params.blobs), rng.integers(0, H, params.blobs)):
            cv2.circle(img, (int(x), int(y)), int(round(params.blob_radius_px)), 1, -1)
        out = img.astype(bool)
    return out


def perturb_image(image: np.ndarray, params: NoiseParams, seed: int, frame: int, camera: int) -> np.ndarray:
    """image: (H, W, 3) uint8 -> (H, W, 3) uint8 with colour imbalance (per camera) and pixel noise (per frame)."""
    if params.color_gain <= 0 and params.color_offset <= 0 and params.image_sigma <= 0:
        return image
    out = image.astype(np.float64)
    if params.color_gain > 0 or params.color_offset > 0:
        rng = _rng(seed, _COLOUR, camera)  # no frame key: the imbalance is a property of the camera
        gain = 1.0 + params.color_gain * rng.normal(size=3)
        offset = params.color_offset * rng.normal(size=3)
        out = out * gain + offset
    if params.image_sigma > 0:
        out = out + _rng(seed, _PIXEL, frame, camera).normal(0.0, params.image_sigma, out.shape)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def perturb_cameras(cameras: list[Camera], params: NoiseParams, seed: int) -> list[Camera]:
    """The calibration a user sees: each camera's orientation, centre and focal length perturbed."""
    if params.calib_rotation_deg <= 0 and params.calib_translation_m <= 0 and params.calib_focal_rel <= 0:
        return list(cameras)
    out = []
    for c, cam in enumerate(cameras):
        rng = _rng(seed, _CALIB, c)
        dR = Rotation.from_rotvec(np.radians(params.calib_rotation_deg) * rng.normal(size=3)).as_matrix()
        R = dR @ cam.R
        centre = cam.center + params.calib_translation_m * rng.normal(size=3)
        K = cam.K.copy()
        K[0, 0] *= 1.0 + params.calib_focal_rel * rng.normal()
        K[1, 1] = K[0, 0] * cam.K[1, 1] / cam.K[0, 0]  # keep the aspect ratio
        out.append(Camera(cam.name, cam.width, cam.height, K, R, -R @ centre, cam.dist))
    return out


def dropped_views(n_frames: int, n_cameras: int, params: NoiseParams, seed: int) -> np.ndarray:
    """(n_frames, n_cameras) bool, True where that camera lacks that frame."""
    if params.drop_rate <= 0:
        return np.zeros((n_frames, n_cameras), bool)
    return _rng(seed, _DROP).random((n_frames, n_cameras)) < params.drop_rate
