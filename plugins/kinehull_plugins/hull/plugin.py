"""Hull stage: the classic voxel visual hull of one frame."""

from __future__ import annotations

from pydantic import Field

from kinehull.artifacts import MultiViewSequence, VoxelHull
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.hull.carving import Grid, auto_bounds, carve


class VoxelCarvingParams(Params):
    resolution: int = Field(64, ge=4, le=1024, description="voxels along the longest side of the bounding box")
    frame: int = Field(0, ge=0, description="frame index to carve")
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = Field(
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
