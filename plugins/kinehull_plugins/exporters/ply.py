"""Exporter stage: a voxel hull as a closed PLY surface mesh."""

from __future__ import annotations

from pydantic import Field

from kinehull.artifacts import VoxelHull
from kinehull.io.ply import voxel_surface_mesh, write_ply
from kinehull.stage import Context, Params, Port, Stage


class HullPlyParams(Params):
    filename: str = Field("hull.ply", pattern=r"^[\w.-]+\.ply$", description="file name under artifacts/")


class HullPly(Stage):
    """Writes a voxel hull's boundary faces as a PLY mesh under the run's artifacts/."""

    kind = "exporter"
    name = "hull-ply"
    Params = HullPlyParams
    inputs = {"hull": Port(VoxelHull)}
    outputs: dict = {}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        vertices, faces = voxel_surface_mesh(hull.occupancy, hull.origin, hull.voxel_size)
        write_ply(ctx.artifact_dir / self.params.filename, vertices, faces=faces)  # type: ignore[attr-defined]
        return {}
