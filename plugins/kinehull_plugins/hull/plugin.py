"""Hull stages: the classic voxel visual hull of one frame, and the refined hull of a whole sequence."""

from __future__ import annotations

from pydantic import Field

from kinehull.artifacts import MultiViewSequence, RigidMotions, VoxelHull
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.hull.carving import Grid, auto_bounds, carve
from kinehull_plugins.hull.refined import refined_hull

#: [[xmin, ymin, zmin], [xmax, ymax, zmax]] in metres.
Box = tuple[tuple[float, float, float], tuple[float, float, float]]


class VoxelCarvingParams(Params):
    resolution: int = Field(64, ge=4, le=1024, description="voxels along the longest side of the bounding box")
    frame: int = Field(0, ge=0, description="frame index to carve")
    bounds: Box | None = Field(
        None, description="[[xmin, ymin, zmin], [xmax, ymax, zmax]] in metres (None: found by a coarse carve)"
    )
    outside_keeps: bool = Field(False, description="a voxel projecting outside an image is kept by that camera")


class VoxelCarving(Stage):
    """Voxel visual hull: keeps voxels whose centre projects inside every silhouette."""

    kind = "hull"
    name = "voxel-carving"
    Params = VoxelCarvingParams
    inputs = {"sequence": Port(MultiViewSequence)}
    outputs = {"hull": Port(VoxelHull)}

    def run(self, ctx: Context, sequence: MultiViewSequence) -> dict:
        p: VoxelCarvingParams = self.params  # type: ignore[assignment]
        if p.frame >= len(sequence):
            raise StageError(f"frame {p.frame} requested, the sequence has {len(sequence)} frames")
        cams, masks = sequence.rig.cameras, sequence.frame(p.frame).masks
        for cam, mask in zip(cams, masks):
            if not mask.any():
                raise StageError(
                    f"frame {sequence.frame_names[p.frame]!r}: camera {cam.name!r} has an empty "
                    "silhouette, so the hull would be empty"
                )
        try:
            bounds = auto_bounds(cams, masks) if p.bounds is None else p.bounds
        except ValueError as exc:
            raise StageError(f"frame {sequence.frame_names[p.frame]!r}: {exc}") from None
        grid = Grid.from_bounds(bounds, p.resolution)
        occupancy = carve(cams, masks, grid, p.outside_keeps)
        return {"hull": VoxelHull(occupancy, grid.origin, grid.voxel_size)}


class RefinedHullParams(Params):
    resolution: int = Field(96, ge=4, le=1024, description="voxels along the longest side of the bounding box")
    part: int = Field(0, ge=0, description="row of the motions to use")
    bounds: Box | None = Field(
        None, description="box in the reference pose, metres (None: the reference frame's hull box)"
    )
    outside_keeps: bool = Field(False, description="a voxel projecting outside an image is kept by that camera")
    max_miss_fraction: float = Field(
        0.05, ge=0, lt=1, description="share of all views a voxel may fall outside of (noisy silhouettes)"
    )
    tolerance_px: float = Field(0.0, ge=0, description="keep voxels up to this many pixels outside a silhouette")


class RefinedVoxelHull(Stage):
    """Refined visual hull (temporal SFS): every camera of every frame carves the reference pose."""

    kind = "hull"
    name = "refined-voxel"
    Params = RefinedHullParams
    inputs = {"sequence": Port(MultiViewSequence), "motions": Port(RigidMotions)}
    outputs = {"hull": Port(VoxelHull, "in the reference pose")}

    def run(self, ctx: Context, sequence: MultiViewSequence, motions: RigidMotions) -> dict:
        p: RefinedHullParams = self.params  # type: ignore[assignment]
        F = len(sequence)
        if motions.poses.shape[1] != F:
            raise StageError(f"motions cover {motions.poses.shape[1]} frames, the sequence {F}")
        if p.part >= len(motions.part_names):
            raise StageError(f"part {p.part} requested, the motions have {len(motions.part_names)}")
        cams = [sequence.rig.cameras] * F
        masks = [sequence.frame(k).masks for k in range(F)]
        grid = None if p.bounds is None else Grid.from_bounds(p.bounds, p.resolution)
        try:
            misses = int(p.max_miss_fraction * F * len(sequence.rig))
            occupancy, grid = refined_hull(
                cams, masks, motions.poses[p.part], grid, p.resolution, p.outside_keeps, p.tolerance_px, misses
            )
        except ValueError as exc:
            raise StageError(str(exc)) from None
        return {"hull": VoxelHull(occupancy, grid.origin, grid.voxel_size)}
