"""One camera's silhouette test of points: the per-voxel definition that carving is built on."""

from __future__ import annotations

import numpy as np

from kinehull.geometry.camera import Camera

from .edt import mask_distance


def sample_masks(
    camera: Camera,
    mask: np.ndarray,
    points: np.ndarray,
    outside: bool = False,
    radius: float = 0.0,
    distance: np.ndarray | None = None,
    tolerance_px: float = 0.0,
) -> np.ndarray:
    """points: (N, 3) -> (N,) bool, True where the point projects onto a silhouette pixel.

    mask: (H, W) bool. Points projecting outside the image (or behind the camera) get ``outside``.
    radius > 0 (metres) keeps a point whose ball of that radius may touch the silhouette: its
    projected radius (plus half a pixel of rounding) is compared with ``distance`` (pixels to the
    silhouette, from ``silhouette_distance``), which makes carving conservative. tolerance_px > 0
    also keeps points up to that many pixels outside the silhouette (noisy boundaries).
    """
    uv = np.rint(camera.project(points))
    ok = camera.in_image(uv)
    result = np.full(len(points), outside)
    idx = uv[ok].astype(np.intp)
    if radius > 0 or tolerance_px > 0:
        if distance is None:
            distance = silhouette_distance(mask)
        allowed = np.full(len(idx), float(tolerance_px))
        if radius > 0:
            allowed += radius * camera.K[0, 0] / np.maximum(camera.depth(points[ok]), 1e-9) + 0.5
        result[ok] = distance[idx[:, 1], idx[:, 0]] <= allowed
    else:
        result[ok] = mask[idx[:, 1], idx[:, 0]]
    return result


def silhouette_distance(mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 distance in pixels from each pixel to the nearest silhouette pixel (0 inside;
    inf everywhere for an empty mask): ``edt.mask_distance``, exact and the same every call."""
    return mask_distance(np.ascontiguousarray(mask, dtype=bool))


def inside_distance(mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 distance in pixels from each silhouette pixel to the nearest background pixel
    (0 outside): ``silhouette_distance(~mask)``, computed on the silhouette's bounding box grown by
    one pixel only. Exact: every pixel beyond that box is background, and for a pixel inside it the
    nearest background pixel clamped to the box is background too and no farther. A subject fills
    a few percent of a studio image, so this is most of a frame's second distance transform saved.
    Deterministic as ``silhouette_distance`` is (an exact integer transform), whatever the box."""
    out = np.zeros(mask.shape, np.float32)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return out
    r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, mask.shape[0])
    c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, mask.shape[1])
    out[r0:r1, c0:c1] = silhouette_distance(~mask[r0:r1, c0:c1])
    return out
