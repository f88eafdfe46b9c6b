"""Exporter stages writing PLY: a voxel hull as a closed surface mesh, aligned CSPs as coloured points."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from kinehull.artifacts import RigidMotions, SurfacePoints, VoxelHull
from kinehull.geometry.rigid import apply, invert
from kinehull.io.ply import voxel_surface_mesh, write_ply
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.exporters.filenames import artifact_filename


class HullPlyParams(Params):
    filename: str = artifact_filename("hull.ply")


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


class CspsPlyParams(Params):
    filename: str = artifact_filename("csps.ply")
    part: int = Field(0, ge=0, description="row of the motions that maps every frame to the reference")


class CspsPly(Stage):
    """Writes the CSPs of every frame, mapped into the reference pose by the motions, as a coloured PLY."""

    kind = "exporter"
    name = "csps-ply"
    Params = CspsPlyParams
    inputs = {"points": Port(SurfacePoints), "motions": Port(RigidMotions)}
    outputs: dict = {}

    def run(self, ctx: Context, points: SurfacePoints, motions: RigidMotions) -> dict:
        p: CspsPlyParams = self.params  # type: ignore[assignment]
        if len(points) != len(motions.frame_names):
            raise StageError(f"{len(points)} frames of points but {len(motions.frame_names)} frames of motions")
        aligned = [apply(invert(motions.poses[p.part, t]), f["positions"]) for t, f in enumerate(points.frames)]
        colors = [f["colors"] for f in points.frames]
        write_ply(ctx.artifact_dir / p.filename, np.concatenate(aligned), colors=np.concatenate(colors))
        return {}
