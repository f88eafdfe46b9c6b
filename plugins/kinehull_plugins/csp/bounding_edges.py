"""Exact image-based bounding edges (paper §2.1): each boundary ray cut by every other silhouette.

For a ray ``X(λ) = C + λ d`` of camera j and another camera i, the camera-i coordinates are the affine
``a + λ b`` (``a = R_i C + T_i``, ``b = R_i d``), so the projected point is the 1D homography
``u(λ) = (A_xy + λ B_xy) / (A_z + λ B_z)`` of a straight image line, with the closed-form inverse
``λ = (A_x − u_x A_z) / (u_x B_z − B_x)``. Every image-rectangle and depth constraint is therefore linear in
λ: the part of the ray that projects into image i (in front of camera i) is one exact λ interval.

Pinhole cameras (exact): the segment is traversed pixel by pixel: the status (inside/outside, with
the nearest-pixel convention of ``hull.carving.sample_masks``) can only change where the line crosses a
grid line ``x = m − ½`` or ``y = m − ½``; the pixels on both sides of every crossing are looked up, and
the crossings where the status changes become λ interval ends, exactly on pixel borders. The interval
sets of all cameras ``i ≠ j`` are intersected. The result is the exact visual hull of the pixel-square
silhouettes.

Work (``ray_kernel``, compiled, one pass per ray): a ray is only traversed inside its envelope, the λ
range of the intersection of the cameras taken so far, tightest silhouette box first; the first
envelope is the intersection of every camera's silhouette box, so a camera whose silhouette box misses
the ray's projected segment empties the ray with no traversal (epipolar culling). Clipping each
camera's intervals to an envelope that holds the intersection leaves the intersection unchanged.

Lens distortion (choice): the line is sampled every ``line_step`` px in camera i's *undistorted
normalised* plane, where it is straight and the λ mapping stays exact; each sample is distorted to a
pixel for the mask lookup, and each run end is bisected 8 times between its outside and inside samples
(exact to ``line_step / 256`` px, unless a crossing shorter than ``line_step`` is skipped: use 0.2 px
for strong distortion). The clip box is the bounding box of the undistorted image border, padded;
samples whose distorted pixel falls outside the image are outside.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from kinehull.geometry.camera import Camera
from kinehull_plugins.csp import ray_kernel
from kinehull_plugins.csp.contours import BoundarySamples, sample_boundaries
from kinehull_plugins.csp.stacks import PixelStack
from kinehull_plugins.hull.carving import sample_masks

_MIN_LENGTH = 1e-9  # metres: shorter segments are dropped


@dataclass(frozen=True)
class BoundingEdges:
    """Bounding edges of all sampled boundary rays, as flat ragged arrays.

    samples: the boundary samples; ray r is ``samples`` row r (camera, contour, index, pixel).
    origins: (R, 3) float64 ray origins (source camera centres).
    directions: (R, 3) float64 unit ray directions.
    seg_ray: (S,) int32 ray of each segment; segments sorted by ray, then by λ.
    seg_start, seg_end: (S,) float64 λ (metres along the ray) of each segment's ends, start < end.
    """

    samples: BoundarySamples
    origins: np.ndarray
    directions: np.ndarray
    seg_ray: np.ndarray
    seg_start: np.ndarray
    seg_end: np.ndarray

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    def endpoints(self) -> np.ndarray:
        """(S, 2, 3) float64 world start and end point of every segment."""
        o, d = self.origins[self.seg_ray], self.directions[self.seg_ray]
        return np.stack([o + self.seg_start[:, None] * d, o + self.seg_end[:, None] * d], axis=1)

    def nonempty_rays(self) -> np.ndarray:
        """(M,) sorted indices of the rays with at least one segment."""
        return np.unique(self.seg_ray)

    @staticmethod
    def of_segments(
        samples: BoundarySamples,
        origins: np.ndarray,
        directions: np.ndarray,
        ray: np.ndarray,
        start: np.ndarray,
        end: np.ndarray,
    ) -> BoundingEdges:
        """The edges of segments (ray, start, end) (M,) each, sorted, without the pieces under 1 nm."""
        keep = end - start > _MIN_LENGTH  # pieces where two cameras' borders meet to rounding error carry nothing
        ray, start, end = ray[keep], start[keep], end[keep]
        order = np.lexsort((start, ray))
        return BoundingEdges(samples, origins, directions, ray[order].astype(np.int32), start[order], end[order])


def check_inputs(
    cameras: Sequence[Camera], masks: Sequence[np.ndarray], images: Sequence[np.ndarray] | None = None
) -> None:
    """Raise ValueError naming the camera for a count mismatch, a wrong mask/image shape or an empty silhouette.

    An empty silhouette is an error, not a skipped view: every point of the object projects inside every
    silhouette, so an empty one means a failed segmentation (or the object out of view) and an empty hull.
    """
    if len(cameras) != len(masks):
        raise ValueError(f"{len(cameras)} cameras but {len(masks)} silhouettes")
    if len(cameras) < 2:
        raise ValueError(f"bounding edges need at least 2 cameras, got {len(cameras)}")
    if images is not None and len(images) != len(cameras):
        raise ValueError(f"{len(cameras)} cameras but {len(images)} images")
    for j, cam in enumerate(cameras):
        m = np.asarray(masks[j])
        if m.shape != (cam.height, cam.width):
            raise ValueError(f"camera {cam.name!r}: silhouette has shape {m.shape}, expected {(cam.height, cam.width)}")
        if not m.any():
            raise ValueError(f"camera {cam.name!r}: the silhouette is empty (the visual hull would be empty)")
        if images is not None:
            im = np.asarray(images[j])
            if im.shape != (cam.height, cam.width, 3):
                raise ValueError(
                    f"camera {cam.name!r}: image has shape {im.shape}, expected {(cam.height, cam.width, 3)}"
                )


def default_max_lambda(cameras: Sequence[Camera]) -> float:
    """Far end of every ray: 4 × the rig's largest centre-to-centre distance (the object is inside the rig)."""
    c = np.stack([cam.center for cam in cameras])
    span = float(np.max(np.linalg.norm(c[:, None] - c[None], axis=-1)))
    return 4.0 * (span if span > 0 else 1.0)


def _clip_box(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Plane in which lines are sampled: (M (3, 3) camera->plane homogeneous map, lo (2,), hi (2,), px_per_unit)."""
    if not cam.has_distortion:
        # Pixel plane: the rint() lookup keeps pixels [-0.5, size - 0.5).
        eps = 1e-6
        return cam.K, np.array([-0.5 + eps, -0.5 + eps]), np.array([cam.width - 0.5 - eps, cam.height - 0.5 - eps]), 1.0
    w, h = cam.width, cam.height
    n = 64
    border = np.concatenate(
        [
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, -0.5)], 1),
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, h - 0.5)], 1),
            np.stack([np.full(n, -0.5), np.linspace(-0.5, h - 0.5, n)], 1),
            np.stack([np.full(n, w - 0.5), np.linspace(-0.5, h - 0.5, n)], 1),
        ]
    )
    und = cv2.undistortPoints(border[:, None, :], cam.K, cam.dist).reshape(-1, 2)
    pad = 0.02 * (und.max(0) - und.min(0))
    return np.eye(3), und.min(0) - pad, und.max(0) + pad, float(max(cam.K[0, 0], cam.K[1, 1]))


@dataclass(frozen=True)
class _Planes:
    """Every camera's sampling plane (``_clip_box``) and boxes in it, stacked for ``ray_kernel``.

    M: (C, 3, 3) camera -> plane map; img_box: (C, 4) x0, y0, x1, y1 of the image in the plane;
    sil_box: (C, 4) the silhouette's bounding box one outside pixel wider (pinhole; the image box with
    distortion); px_unit: (C,) pixels per plane unit; pinhole: (C,) bool; K: (C, 3, 3); dist: (C, 5).
    """

    M: np.ndarray
    img_box: np.ndarray
    sil_box: np.ndarray
    px_unit: np.ndarray
    pinhole: np.ndarray
    K: np.ndarray
    dist: np.ndarray

    @staticmethod
    def of(cameras: Sequence[Camera], masks: Sequence[np.ndarray]) -> _Planes:
        boxes = [_clip_box(c) for c in cameras]
        img_box = np.stack([np.r_[b[1], b[2]] for b in boxes])
        sil_box = img_box.copy()
        pinhole = np.array([not c.has_distortion for c in cameras])
        for c, m in enumerate(masks):
            if pinhole[c]:
                # Only the silhouette's bounding box, one outside pixel wider, is traversed: the rest is outside.
                ys, xs = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
                sil_box[c, :2] = np.maximum(img_box[c, :2], [xs[0] - 1.5, ys[0] - 1.5])
                sil_box[c, 2:] = np.minimum(img_box[c, 2:], [xs[-1] + 1.5, ys[-1] + 1.5])
        return _Planes(
            M=np.stack([b[0] for b in boxes]),
            img_box=img_box,
            sil_box=sil_box,
            px_unit=np.array([b[3] for b in boxes]),
            pinhole=pinhole,
            K=np.stack([c.K for c in cameras]),
            dist=np.stack([c.dist for c in cameras]),
        )


def cut_rays(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    source: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    line_step: float = 0.5,
    outside_keeps: bool = False,
    lam_max: float = 10.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ segments of every ray inside the silhouettes of all cameras but its source (``ray_kernel``).

    masks: one (H, W) bool per camera; source: (R,) int camera of each ray; origins, directions: (R, 3)
    (unit directions). Returns (ray (M,) int64, start (M,), end (M,)) sorted by ray then start.
    """
    planes = _Planes.of(cameras, masks)
    stack = PixelStack.of(masks)
    return ray_kernel.cut_rays(
        np.ascontiguousarray(origins, np.float64),
        np.ascontiguousarray(directions, np.float64),
        np.asarray(source, np.int64),
        planes.M @ np.stack([c.R for c in cameras]),
        np.einsum("cij,cj->ci", planes.M, np.stack([c.T for c in cameras])),
        planes.img_box,
        planes.sil_box,
        planes.px_unit,
        planes.pinhole,
        planes.K,
        planes.dist,
        stack.flat,
        stack.offset,
        stack.width,
        stack.height,
        float(line_step),
        bool(outside_keeps),
        float(lam_max),
    )


def bounding_edges(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    step: int = 2,
    samples: BoundarySamples | None = None,
    line_step: float = 0.5,
    outside_keeps: bool = False,
    max_lambda: float | None = None,
) -> BoundingEdges:
    """Exact image-based bounding edges of every sampled silhouette boundary point.

    masks: one (H, W) bool per camera. step: contour sampling (ignored when ``samples`` is given).
    line_step: pixels between samples of a projected ray. outside_keeps: a camera does not cut the parts of
    a ray it cannot see (outside its image or behind it). max_lambda: far end of the rays (metres),
    default ``default_max_lambda``. Raises ValueError (naming the camera) on bad shapes or an empty silhouette.
    """
    check_inputs(cameras, masks)
    masks = [np.asarray(m, bool) for m in masks]
    lam_max = default_max_lambda(cameras) if max_lambda is None else float(max_lambda)
    samples = sample_boundaries(masks, step) if samples is None else samples
    origins, directions = boundary_rays(cameras, samples)
    ray, s, e = cut_rays(cameras, masks, samples.camera, origins, directions, line_step, outside_keeps, lam_max)
    return BoundingEdges.of_segments(samples, origins, directions, ray, s, e)


def boundary_rays(cameras: Sequence[Camera], samples: BoundarySamples) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) origins (source camera centres) and (N, 3) unit directions of the samples' rays."""
    origins = np.zeros((len(samples), 3))
    directions = np.zeros((len(samples), 3))
    for j, cam in enumerate(cameras):
        idx = samples.of_camera(j)
        origins[idx] = cam.center
        directions[idx] = cam.pixel_rays(samples.pixels[idx])
    return origins, directions


def bounding_edges_reference(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    samples: BoundarySamples,
    rays: np.ndarray | None = None,
    lam_step: float = 5e-4,
    lam_range: tuple[float, float] | None = None,
    outside_keeps: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-ray reference: plain loops, dense λ sampling, ``sample_masks`` lookups (for tests and benchmarks).

    rays: (M,) indices into ``samples`` (default all). lam_step: metres between λ samples over
    ``lam_range`` (default (0, default_max_lambda)). Returns (ray, start, end) like ``BoundingEdges``'s
    seg_ray / seg_start / seg_end, each end at the midpoint between an inside and an outside sample.
    """
    check_inputs(cameras, masks)
    lo, hi = lam_range if lam_range is not None else (0.0, default_max_lambda(cameras))
    lam = np.arange(lo + lam_step / 2, hi, lam_step)
    rays = np.arange(len(samples)) if rays is None else np.asarray(rays)
    out_r, out_s, out_e = [], [], []
    for r in rays:
        j = int(samples.camera[r])
        cam = cameras[j]
        d = cam.pixel_rays(samples.pixels[r][None])[0]
        pts = cam.center + lam[:, None] * d
        inside = np.ones(len(lam), bool)
        for i, (other, mask) in enumerate(zip(cameras, masks)):
            if i != j:
                inside &= sample_masks(other, np.asarray(mask, bool), pts, outside_keeps)
        edges = np.diff(np.r_[0, inside.astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            out_r.append(r)
            out_s.append(lam[a] - lam_step / 2 if a > 0 else lo)
            out_e.append(lam[b - 1] + lam_step / 2 if b < len(lam) else hi)
    return np.asarray(out_r, np.int64), np.asarray(out_s, float), np.asarray(out_e, float)
