"""Refined visual hull (paper §2.3): silhouettes of all frames carved into the reference pose.

With ``X_t = M_t X_ref`` (``M_t = (R_t, t_t)``), a camera ``(R, T)`` of frame t sees a reference
point at ``x_cam = R (R_t X + t_t) + T``: it is a virtual camera ``(R R_t, R t_t + T)`` looking at the
object in the reference pose. Carving with every virtual camera of every frame gives a hull at least
as tight as any single frame's (exactly, with exact motions), from many more viewpoints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinehull.geometry.camera import Camera

from .carving import Grid, auto_bounds, carve


def virtual_cameras(cameras: Sequence[Camera], M: np.ndarray) -> list[Camera]:
    """Cameras of a frame whose object pose is ``X_t = M X_ref``, re-posed to view the reference pose."""
    R_t, t_t = M[:3, :3], M[:3, 3]
    return [c.with_pose(c.R @ R_t, c.R @ t_t + c.T) for c in cameras]


def refined_hull(
    cameras_per_frame: Sequence[Sequence[Camera]],
    masks_per_frame: Sequence[Sequence[np.ndarray]],
    poses: np.ndarray,
    grid: Grid | None = None,
    resolution: int = 96,
    outside_keeps: bool = False,
    tolerance_px: float = 0.0,
    max_misses: int = 0,
) -> tuple[np.ndarray, Grid]:
    """Occupancy (nx, ny, nz) bool of the refined hull in the reference pose, and its grid.

    cameras_per_frame / masks_per_frame: per frame, its cameras and (H, W) bool silhouettes.
    poses: (F, 4, 4) ``X_t = M_t X_ref`` (e.g. from ``align_sequence``). grid: voxel grid in the
    reference pose; if None, the box of the reference-frame hull (``auto_bounds`` over the frame
    whose pose is closest to the identity) at ``resolution`` voxels along its longest side.
    outside_keeps, tolerance_px, max_misses: as in ``carve`` (with hundreds of views, a noisy
    boundary in a few of them would otherwise carve the true shape away). Carved coarse to fine
    like ``carve``: octree cells carry their count of missed views down to their children.
    """
    poses = np.asarray(poses, dtype=np.float64)
    F = len(cameras_per_frame)
    if len(masks_per_frame) != F or poses.shape != (F, 4, 4):
        raise ValueError(f"{F} camera sets, {len(masks_per_frame)} mask sets and poses {poses.shape} do not agree")
    virtual = [virtual_cameras(cams, M) for cams, M in zip(cameras_per_frame, poses)]
    if grid is None:
        ref = int(np.argmin(np.linalg.norm(poses - np.eye(4), axis=(1, 2))))
        grid = Grid.from_bounds(auto_bounds(virtual[ref], list(masks_per_frame[ref])), resolution)
    cams = [c for vc in virtual for c in vc]
    masks = [m for ms in masks_per_frame for m in ms]
    return carve(cams, masks, grid, outside_keeps, tolerance_px=tolerance_px, max_misses=max_misses), grid
