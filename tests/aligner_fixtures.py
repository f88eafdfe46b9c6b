"""Cached frames of the analytic 'person' scene shared by the aligner and refined-hull tests.

Cached here, once per test session, because the 6-frame turntable alignment takes seconds.
"""

from functools import lru_cache

import cv2
import numpy as np

from kinehull.geometry import rigid
from kinehull_plugins.aligner import CSPSet, FrameImages, align_sequence
from kinehull_plugins.studio import analytic

SCENE = analytic.person_scene()
CAMERAS = tuple(analytic.person_cameras(8, 320, 240))
SMALL_MOTION = rigid.from_params(np.array([0.03, -0.04, 0.05, 0.03, -0.02, 0.015]))  # ~4 deg, ~4 cm


def jitter_mask(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Flip each contour pixel (either side) with probability 1/2: +-1 px silhouette jitter."""
    m = mask.astype(np.uint8)
    k = np.ones((3, 3), np.uint8)
    band = cv2.dilate(m, k).astype(bool) & ~cv2.erode(m, k).astype(bool)
    flip = band & (rng.random(mask.shape) < 0.5)
    return mask ^ flip


@lru_cache(maxsize=32)
def frame(pose_key: tuple, label: str, noise: float = 0.0, jitter: bool = False, seed: int = 0):
    """(FrameImages, CSPSet) of SCENE at pose ``np.array(pose_key).reshape(4, 4)``, seen by CAMERAS."""
    M = np.array(pose_key).reshape(4, 4)
    r = SCENE.render(CAMERAS, M)
    images, masks = r.images, r.masks
    rng = np.random.default_rng(seed)
    if noise:
        images = np.clip(images + rng.normal(0, noise, images.shape), 0, 255).astype(np.float32)
    if jitter:
        masks = np.stack([jitter_mask(m, rng) for m in masks])
    csps = CSPSet(*SCENE.visible_points(CAMERAS, M, n=700, seed=seed + 1))
    return FrameImages(CAMERAS, images, masks, label), csps


def key(M: np.ndarray) -> tuple:
    return tuple(np.round(M, 12).ravel().tolist())


@lru_cache(maxsize=2)
def turntable_run(n_frames: int = 6, strategy: str = "chain+refine"):
    """Frames, CSPs, true poses and the poses align_sequence estimates for a turntable motion."""
    true = analytic.turntable_poses(n_frames, step_deg=8.0, drift=(0.01, 0.006, 0.0))
    data = [frame(key(M), f"t{k}", seed=10 + k) for k, M in enumerate(true)]
    frames = [d[0] for d in data]
    csps = [d[1] for d in data]
    calls = []
    poses, infos = align_sequence(csps, frames, strategy=strategy, progress=lambda *a: calls.append(a))
    return frames, csps, true, poses, infos, calls
