"""Silhouette boundary sampling: every outer and hole contour of each mask, sampled every ``step`` pixels."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BoundarySamples:
    """Sampled boundary points of all cameras, flat.

    pixels: (N, 2) float64 ray points (x right, y down): the boundary pixel's centre (default), or with
        ``subpixel=True`` moved half a pixel step outwards (midway to the first outside pixel).
    inner: (N, 2) int32 the boundary pixel itself (inside the silhouette): where the source camera's
        colour is read.
    camera: (N,) int16 camera index.
    contour: (N,) int32 contour id, unique within its camera (0, 1, ... in cv2.findContours order).
    index: (N,) int32 position of the sample along its contour (0 .. n_c - 1, in contour order).
    length: (N,) int32 number of samples on that contour, so neighbours are ``(index ± 1) mod length``.
    hole: (N,) bool, True for samples on a hole (inner) contour.
    """

    pixels: np.ndarray
    inner: np.ndarray
    camera: np.ndarray
    contour: np.ndarray
    index: np.ndarray
    length: np.ndarray
    hole: np.ndarray

    def __len__(self) -> int:
        return len(self.pixels)

    def of_camera(self, j: int) -> np.ndarray:
        """(M,) flat indices of the samples of camera ``j``."""
        return np.flatnonzero(self.camera == j)


def outward_shift(mask: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(N, 2) offsets moving boundary pixels (N, 2) int of mask (H, W) bool halfway to the outside pixels.

    Why one might: a ray through an inside boundary pixel's centre cuts into the object by up to a pixel
    (a chord, not a tangent); the silhouette's true edge lies between the inside and outside pixel centres.
    Direction: minus the gradient of the blurred mask; length: half the spacing of the digital edge
    lines along it, ``0.5 * max(|n_x|, |n_y|)`` (0.5 px for axis-aligned edges, 0.35 px for diagonals).
    """
    soft = cv2.GaussianBlur(mask.astype(np.float32), (5, 5), 1.0)
    gx = cv2.Sobel(soft, cv2.CV_32F, 1, 0, ksize=3)[pixels[:, 1], pixels[:, 0]]
    gy = cv2.Sobel(soft, cv2.CV_32F, 0, 1, ksize=3)[pixels[:, 1], pixels[:, 0]]
    g = -np.stack([gx, gy], 1).astype(np.float64)
    norm = np.linalg.norm(g, axis=1, keepdims=True)
    n = np.divide(g, norm, out=np.zeros_like(g), where=norm > 1e-6)  # thin features: no shift
    return n * (0.5 * np.abs(n).max(axis=1, keepdims=True))


def sample_contours(
    mask: np.ndarray, step: int = 2, subpixel: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary samples of one mask.

    mask: (H, W) bool. step: keep every ``step``-th 8-connected boundary pixel of each contour.
    subpixel: move each point half a pixel outwards (``outward_shift``). Off by default: measured on
    analytic spheres, the shifted rays miss the object by ~2 mm (a quarter pixel) and the source pixel's
    colour no longer belongs to the ray, while centre rays cut a chord whose entry point is on the surface
    and is the point the source pixel shows (CSP error 0.07 mm median vs 1.9 mm).
    Returns pixels (N, 2) float64, inner (N, 2) int32, contour (N,) int32, index (N,) int32,
    length (N,) int32, hole (N,) bool.
    """
    if step < 1:
        raise ValueError(f"contour step must be >= 1, got {step}")
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    # RETR_CCOMP: outer boundaries and hole boundaries (two levels); CHAIN_APPROX_NONE keeps every
    # 8-connected boundary pixel, so consecutive samples are ``step`` chain links apart.
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    pix, cid, idx, length, hole = [], [], [], [], []
    for c, pts in enumerate(contours):  # loop over contours (few), not pixels
        pts = pts.reshape(-1, 2)[::step]
        n = len(pts)
        pix.append(pts.astype(np.float64))
        cid.append(np.full(n, c, np.int32))
        idx.append(np.arange(n, dtype=np.int32))
        length.append(np.full(n, n, np.int32))
        # In CCOMP's two-level hierarchy a contour with a parent is a hole.
        hole.append(np.full(n, hierarchy[0, c, 3] >= 0))
    if not pix:
        return (
            np.zeros((0, 2)),
            np.zeros((0, 2), np.int32),
            *(np.zeros(0, np.int32) for _ in range(3)),
            np.zeros(0, bool),
        )
    inner = np.concatenate(pix).astype(np.int32)
    pixels = inner.astype(np.float64)
    if subpixel:
        pixels += outward_shift(m.astype(bool), inner)
    return pixels, inner, np.concatenate(cid), np.concatenate(idx), np.concatenate(length), np.concatenate(hole)


def sample_boundaries(masks: Sequence[np.ndarray], step: int = 2, subpixel: bool = False) -> BoundarySamples:
    """Boundary samples of every mask (one (H, W) bool per camera), concatenated in camera order."""
    parts = [sample_contours(m, step, subpixel) for m in masks]
    if not parts:
        z = np.zeros(0, np.int32)
        return BoundarySamples(
            np.zeros((0, 2)), np.zeros((0, 2), np.int32), z.astype(np.int16), z, z, z, z.astype(bool)
        )
    return BoundarySamples(
        pixels=np.concatenate([p[0] for p in parts]),
        inner=np.concatenate([p[1] for p in parts]),
        camera=np.concatenate([np.full(len(p[0]), j, np.int16) for j, p in enumerate(parts)]),
        contour=np.concatenate([p[2] for p in parts]),
        index=np.concatenate([p[3] for p in parts]),
        length=np.concatenate([p[4] for p in parts]),
        hole=np.concatenate([p[5] for p in parts]),
    )


def contour_neighbours(camera: np.ndarray, contour: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Left and right neighbours along the contour, for any subset of samples (e.g. the kept CSPs).

    camera, contour, index: (N,) integer keys of each point. Returns (N, 2) int64 row indices of the
    point whose ``index`` is the previous / next present one on the same (camera, contour), cyclically;
    -1 where the contour holds only that point. Gaps (dropped samples) are skipped over.
    """
    n = len(index)
    out = np.full((n, 2), -1, np.int64)
    if n == 0:
        return out
    order = np.lexsort((index, contour, camera))
    key_c, key_k = camera[order].astype(np.int64), contour[order].astype(np.int64)
    new = np.r_[True, (key_c[1:] != key_c[:-1]) | (key_k[1:] != key_k[:-1])]
    group = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], n]  # exclusive
    first, last = starts[group], ends[group] - 1
    pos = np.arange(n)
    prev = np.where(pos == first, last, pos - 1)
    nxt = np.where(pos == last, first, pos + 1)
    single = first == last
    out[order, 0] = np.where(single, -1, order[prev])
    out[order, 1] = np.where(single, -1, order[nxt])
    return out
