"""Coarse-to-fine carving: decide whole octree cells where the silhouettes agree on all their voxels.

A cell of side 2^L voxels is tested in each camera through the pixel rectangle that bounds the
rounded projections of all its voxel centres (``footprint.box_pixels``). If every pixel of the
rectangle passes, every voxel passes that camera; if none does, every voxel misses it; otherwise
the camera leaves the cell undecided. A cell missed by more than ``max_misses`` cameras is empty,
one that cannot reach that many misses even counting its undecided cameras is full, and any
other is split into its 8 children, which inherit the cameras already decided. Single voxels
left undecided are tested exactly (``sample_masks``), in the cameras still undecided only. The
tests err only towards "undecided", so the occupancy equals testing every voxel centre, while the
work follows the cells near the hull's surface (about n^2 of them, not n^3).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinehull.geometry.camera import Camera

from .footprint import PassTable, box_pixels
from .silhouette import sample_masks, silhouette_distance

#: Octree cells along the longest grid side at the top level.
_TOP_CELLS = 16
_CHILD_OFFSETS = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=np.intp)


class SilhouetteTest:
    """One camera's carving test (the arguments of ``sample_masks``), for points and for boxes.

    mask: (H, W) bool; distance: its ``silhouette_distance`` (needed when radius or tolerance_px
    is > 0; computed when None).
    """

    def __init__(
        self,
        camera: Camera,
        mask: np.ndarray,
        outside: bool = False,
        radius: float = 0.0,
        distance: np.ndarray | None = None,
        tolerance_px: float = 0.0,
    ):
        if (radius > 0 or tolerance_px > 0) and distance is None:
            distance = silhouette_distance(mask)
        self.camera, self.mask, self.distance = camera, mask, distance
        self.outside, self.radius, self.tolerance_px = outside, radius, float(tolerance_px)
        if distance is None:
            passes = mask
        else:
            # With a radius every sample's allowance exceeds tolerance + 0.5 px, so these pixels pass
            # whatever the depth (the same float sum as in ``sample_masks``).
            passes = distance <= self.tolerance_px + (0.5 if radius > 0 else 0.0)
        self.table = PassTable(passes, outside)

    def points(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) -> (N,) bool, exactly ``sample_masks``."""
        return sample_masks(self.camera, self.mask, points, self.outside, self.radius, self.distance, self.tolerance_px)

    def boxes(self, lo: np.ndarray, extent: float) -> tuple[np.ndarray, np.ndarray]:
        """lo: (K, 3) min corners of cubes of edge ``extent`` -> (K,) bool each: every point of the
        cube passes, every point misses (both False: undecided)."""
        px = box_pixels(self.camera, lo, extent)
        n, area = self.table.count(px.u0, px.u1, px.v0, px.v1)
        all_pass = n == area
        if self.radius > 0:
            # A pixel passes only within its depth's allowance of a silhouette pixel (all of which pass).
            reach = self.tolerance_px + self.radius * self.camera.K[0, 0] / np.maximum(px.zmin, 1e-9) + 0.5
            all_miss = ~self.table.any_near(px, np.where(px.front, reach, 0.0))
        else:
            all_miss = n == 0
        return (
            np.where(px.front, all_pass, px.behind & self.outside),
            np.where(px.front, all_miss, px.behind & (not self.outside)),
        )


def octree_carve(
    tests: Sequence[SilhouetteTest],
    origin: np.ndarray,
    voxel_size: float,
    shape: tuple[int, int, int],
    max_misses: int = 0,
) -> np.ndarray:
    """Occupancy (nx, ny, nz) bool of the voxels (centres ``origin + ijk * voxel_size``) that fail
    at most ``max_misses`` of the tests, coarse to fine."""
    n = np.array(shape, dtype=np.intp)
    top = max(1, int(np.ceil(np.log2(max(n.max(), 2) / _TOP_CELLS))))
    counts = -(-n // (1 << top))
    occ = np.zeros(tuple(counts << top), dtype=bool)
    cells = np.argwhere(np.ones(tuple(counts), dtype=bool))
    misses = np.zeros(len(cells), dtype=np.int32)
    undecided = np.ones((len(tests), len(cells)), dtype=bool)  # (camera, cell)
    for level in range(top, 0, -1):
        side = 1 << level
        lo = origin + (cells * side) * voxel_size
        for j, test in enumerate(tests):
            idx = np.flatnonzero(undecided[j] & (misses <= max_misses))
            if idx.size:
                all_pass, all_miss = test.boxes(lo[idx], (side - 1) * voxel_size)
                undecided[j, idx] = ~(all_pass | all_miss)
                misses[idx] += all_miss
        alive = misses <= max_misses
        full = alive & (misses + undecided.sum(axis=0) <= max_misses)
        _fill(occ, cells[full], side)
        split = alive & ~full
        cells, keep = _children(cells[split], n, side >> 1)
        misses = np.repeat(misses[split], 8)[keep]
        undecided = np.repeat(undecided[:, split], 8, axis=1)[:, keep]
    centres = origin + cells * voxel_size
    for j, test in enumerate(tests):
        idx = np.flatnonzero(undecided[j] & (misses <= max_misses))
        misses[idx] += ~test.points(centres[idx])
    inside = cells[misses <= max_misses]
    occ[inside[:, 0], inside[:, 1], inside[:, 2]] = True
    return np.ascontiguousarray(occ[: n[0], : n[1], : n[2]])


def _children(cells: np.ndarray, n: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """cells: (K, 3) -> their (8K', 3) children of ``side`` voxels that start inside the grid ``n``
    (3,), and the (8K,) bool that selects them from all 8K children."""
    children = (cells[:, None, :] * 2 + _CHILD_OFFSETS).reshape(-1, 3)
    keep = np.all(children * side < n, axis=1)
    return children[keep], keep


def _fill(occ: np.ndarray, cells: np.ndarray, side: int) -> None:
    """Set the blocks of ``side`` voxels a side at cells (K, 3) of ``occ`` (sides multiples of ``side``)."""
    a, b, c = (s // side for s in occ.shape)
    occ.reshape(a, side, b, side, c, side)[cells[:, 0], :, cells[:, 1], :, cells[:, 2], :] = True
