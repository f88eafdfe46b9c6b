"""Comparison variant: surface voxels of the carved hull, coloured by the same visibility rule.

A surface voxel is an occupied voxel with at least one empty 6-neighbour (grid border counts as empty).
Its position is the voxel centre (error up to half a voxel diagonal), its colour the mean over the
cameras that see it (``surface_points.visibility``), with the colour variance reported as for CSPs. It has no
source camera or contour: those fields are -1 and there are no segments.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from kinehull.geometry.camera import Camera
from kinehull_plugins.csp.bounding_edges import check_inputs
from kinehull_plugins.csp.surface_points import CSPArrays, colour_stats, visibility
from kinehull_plugins.hull.carving import Grid, auto_bounds, carve


def surface_voxels(occupancy: np.ndarray) -> np.ndarray:
    """occupancy: (nx, ny, nz) bool -> same shape bool, occupied with an empty 6-neighbour."""
    inner = ndimage.binary_erosion(occupancy, structure=ndimage.generate_binary_structure(3, 1), border_value=0)
    return occupancy & ~inner


def extract_voxel_surface_points(
    cameras: Sequence[Camera],
    images: np.ndarray | Sequence[np.ndarray],
    masks: np.ndarray | Sequence[np.ndarray],
    resolution: int = 96,
    bounds: np.ndarray | None = None,
    n_tests: int = 8,
    outside_keeps: bool = False,
) -> CSPArrays:
    """Surface voxels of the carved hull as ``CSPArrays`` (camera / contour / contour_index = -1, no segments).

    resolution: voxels along the longest axis of ``bounds`` ((2, 3), default ``auto_bounds``).
    """
    check_inputs(cameras, masks, images)
    masks = [np.asarray(m, bool) for m in masks]
    bounds = auto_bounds(cameras, masks) if bounds is None else np.asarray(bounds, float)
    grid = Grid.from_bounds(bounds, resolution)
    occ = carve(cameras, masks, grid, outside_keeps)
    surf = np.argwhere(surface_voxels(occ))
    n = len(surf)
    if n == 0:
        return CSPArrays.empty(len(cameras))
    pos = grid.origin + surf * grid.voxel_size
    # The first visibility test must clear the voxel's own cell: 1.5 voxel sizes.
    vis = visibility(
        cameras, masks, pos, grid.bounds, None, n_tests, offset=1.5 * grid.voxel_size, outside_keeps=outside_keeps
    )
    col, var = colour_stats(cameras, images, pos, vis)
    minus = np.full(n, -1)
    return CSPArrays(
        positions=pos,
        colors=col,
        camera=minus.astype(np.int16),
        contour=minus.astype(np.int32),
        contour_index=minus.astype(np.int32),
        visible=vis,
        variance=var,
        segments=np.zeros((0, 2, 3)),
        segment_ray=np.zeros(0, np.int32),
    )
