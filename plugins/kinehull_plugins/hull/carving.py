"""Voxel visual hull: keep the voxels whose centre projects inside every silhouette.

``sample_masks`` and ``silhouette_distance`` live in ``silhouette`` and are imported from here too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinehull.geometry.camera import Camera

from .octree import SilhouetteTest, octree_carve
from .silhouette import sample_masks, silhouette_distance

_CHUNK = 1 << 20  # voxels projected at once: bounds memory at ~100 MB whatever the resolution


@dataclass(frozen=True)
class Grid:
    """A regular voxel grid.

    origin: (3,) centre of voxel (0, 0, 0), metres.
    voxel_size: edge length, metres.
    shape: (nx, ny, nz).
    """

    origin: np.ndarray
    voxel_size: float
    shape: tuple[int, int, int]

    @staticmethod
    def from_bounds(bounds: np.ndarray, resolution: int) -> Grid:
        """bounds: (2, 3) min and max corners; resolution: voxels along the longest axis."""
        bounds = np.asarray(bounds, dtype=np.float64)
        extent = bounds[1] - bounds[0]
        if np.any(extent <= 0):
            raise ValueError(f"hull bounds {bounds.tolist()} have a non-positive extent")
        size = float(extent.max() / resolution)
        shape = tuple(int(n) for n in np.maximum(1, np.ceil(extent / size - 1e-9)))
        return Grid(bounds[0] + size / 2, size, shape)  # type: ignore[arg-type]

    def centres(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(M, 3) centres of voxels with flat (C-order) indices in ``[start, stop)``."""
        stop = int(np.prod(self.shape)) if stop is None else stop
        ijk = np.stack(np.unravel_index(np.arange(start, stop), self.shape), axis=1)
        return self.origin + ijk * self.voxel_size

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) outer corners of the grid."""
        half = self.voxel_size / 2
        return np.stack([self.origin - half, self.origin + (np.array(self.shape) - 1) * self.voxel_size + half])


def carve(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    grid: Grid,
    outside_keeps: bool = False,
    conservative: bool = False,
    tolerance_px: float = 0.0,
    max_misses: int = 0,
    distances: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """Occupancy (nx, ny, nz) bool of the voxels whose centre is inside every silhouette.

    masks: one (H, W) bool per camera. ``outside_keeps``: a voxel projecting outside an image is
    not carved by that camera (for rigs where the object leaves some views). ``conservative``: keep
    a voxel if any part of it may project into every silhouette (nothing thin is lost). For noisy
    silhouettes: ``tolerance_px`` keeps voxels that many pixels outside a silhouette, and
    ``max_misses`` keeps voxels that fall outside at most that many silhouettes. ``distances``:
    the masks' ``silhouette_distance`` where the caller already has them.

    Coarse to fine (see ``octree_carve``): the result equals ``carve_reference`` voxel for voxel.
    """
    radius = _ball_radius(cameras, masks, grid, conservative)
    dists = [None] * len(masks) if distances is None else distances  # SilhouetteTest makes missing ones
    tests = [
        SilhouetteTest(cam, np.asarray(m, dtype=bool), outside_keeps, radius, d, tolerance_px)
        for cam, m, d in zip(cameras, masks, dists)
    ]
    return octree_carve(tests, grid.origin, grid.voxel_size, grid.shape, max_misses)


def carve_reference(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    grid: Grid,
    outside_keeps: bool = False,
    conservative: bool = False,
    tolerance_px: float = 0.0,
    max_misses: int = 0,
    distances: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """``carve`` by testing every voxel centre (the definition; tests compare ``carve`` with it)."""
    radius = _ball_radius(cameras, masks, grid, conservative)
    if distances is None and (conservative or tolerance_px > 0):
        distances = [silhouette_distance(m) for m in masks]
    total = int(np.prod(grid.shape))
    occupied = np.zeros(total, dtype=bool)
    for start in range(0, total, _CHUNK):
        stop = min(total, start + _CHUNK)
        occupied[start:stop] = inside_silhouettes(
            cameras, masks, grid.centres(start, stop), outside_keeps, radius, distances, tolerance_px, max_misses
        )
    return occupied.reshape(grid.shape)


def _ball_radius(cameras: Sequence[Camera], masks: Sequence[np.ndarray], grid: Grid, conservative: bool) -> float:
    """The radius of the ball around each voxel centre that carving tests (0: the centre only),
    after checking that there is one silhouette per camera."""
    if len(cameras) != len(masks):
        raise ValueError(f"{len(cameras)} cameras but {len(masks)} silhouettes")
    return grid.voxel_size * np.sqrt(3) / 2 if conservative else 0.0


def inside_silhouettes(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    points: np.ndarray,
    outside_keeps: bool = False,
    radius: float = 0.0,
    distances: Sequence[np.ndarray | None] | None = None,
    tolerance_px: float = 0.0,
    max_misses: int = 0,
) -> np.ndarray:
    """points: (N, 3) -> (N,) bool, inside all silhouettes but at most ``max_misses`` (the visual
    hull test; other arguments as in ``sample_masks``, ``distances`` one per camera or None)."""
    misses = np.zeros(len(points), dtype=np.int32)
    for j, (cam, mask) in enumerate(zip(cameras, masks)):
        # Only the points still inside are projected: most are carved by the first views.
        idx = np.flatnonzero(misses <= max_misses)
        if idx.size == 0:
            break
        dist = None if distances is None else distances[j]
        misses[idx] += ~sample_masks(cam, mask, points[idx], outside_keeps, radius, dist, tolerance_px)
    return misses <= max_misses


def auto_bounds(
    cameras: Sequence[Camera], masks: Sequence[np.ndarray], coarse: int = 48, margin: float = 0.05, passes: int = 3
) -> np.ndarray:
    """(2, 3) box around the object by repeated coarse conservative carving, padded.

    The first box is a cube centred on the mean camera centre with half-size the largest centre
    distance, so it holds anything the rig surrounds; each pass carves it conservatively (thin limbs
    survive the coarse voxels) and shrinks it to the occupied voxels. ``margin``: final padding as a
    fraction of the extent.
    """
    centres = np.stack([c.center for c in cameras])
    mid = centres.mean(axis=0)
    half = np.abs(centres - mid).max() or 1.0
    bounds = np.stack([mid - half, mid + half])
    distances = [silhouette_distance(m) for m in masks]
    for _ in range(passes):
        grid = Grid.from_bounds(bounds, coarse)
        occ = carve(cameras, masks, grid, conservative=True, distances=distances)
        if not occ.any():
            raise ValueError("the silhouettes share no common volume inside the camera rig (empty hull)")
        ijk = np.argwhere(occ)
        bounds = np.stack(
            [
                grid.origin + (ijk.min(axis=0) - 0.5) * grid.voxel_size,
                grid.origin + (ijk.max(axis=0) + 0.5) * grid.voxel_size,
            ]
        )
    pad = (bounds[1] - bounds[0]) * margin
    return np.stack([bounds[0] - pad, bounds[1] + pad])
