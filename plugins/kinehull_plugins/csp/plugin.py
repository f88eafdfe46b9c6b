"""CSP extractor stages: bounding edges and coloured surface points of every frame (paper §2.1-2.2)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field

from kinehull.artifacts import FrameViews, MultiViewSequence, SurfacePoints
from kinehull.geometry.camera import Camera
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.batches import map_frames
from kinehull_plugins.csp.surface_points import extract_csps
from kinehull_plugins.csp.voxel_surface import extract_voxel_surface_points


@dataclass(frozen=True)
class FrameExtractor:
    """Runs an extractor on one frame's views (picklable for process executors: what a worker receives
    per frame is this small object, a few kB with the cameras, and the frame's own images and masks).
    The views go as one array per camera: the extractors take cameras of different image sizes."""

    fn: Callable[..., Any]
    cameras: tuple[Camera, ...]
    options: tuple[tuple[str, Any], ...]

    def __call__(self, item: tuple[str, FrameViews]) -> Any:
        name, views = item
        try:
            return self.fn(self.cameras, views.images, views.masks, **dict(self.options))
        except ValueError as exc:
            raise StageError(f"frame {name!r}: {exc}") from None


def _extract_all(ctx: Context, sequence: MultiViewSequence, fn: Callable[..., Any], options: dict) -> SurfacePoints:
    extractor = FrameExtractor(fn, sequence.rig.cameras, tuple(options.items()))
    names = sequence.frame_names
    per_frame = map_frames(ctx, extractor, len(names), lambda k: (names[k], sequence.frame(k)), "surface points")
    for name, pts in zip(sequence.frame_names, per_frame):
        if len(pts) == 0:
            ctx.warn(f"frame {name!r}: every bounding edge is empty (silhouettes disagree); no surface points")
    return SurfacePoints.from_objects(per_frame, sequence.frame_names, sequence.rig.names)


class BoundingEdgeParams(Params):
    step: int = Field(2, ge=1, description="boundary sampling step along each silhouette contour, pixels")
    samples_per_edge: int = Field(24, ge=2, description="colour samples along each bounding edge")
    refine: int = Field(8, ge=0, description="extra samples around the best one")
    line_step: float = Field(0.5, gt=0, le=2, description="sampling step of projected rays, pixels")
    select: Literal["variance", "midpoint"] = Field(
        "variance", description="the CSP of an edge: minimum colour variance (paper) or the edge midpoint"
    )
    n_tests: int = Field(8, ge=1, description="points tested along the segment to a camera for visibility")
    outside_keeps: bool = Field(False, description="a ray leaving another camera's image is not cut by it")
    max_colour_rms: float = Field(
        0.0,
        ge=0,
        description="keep only CSPs that two or more cameras see with colours within this of their mean (RMS RGB "
        "distance, grey levels; 0: keep all)",
    )


#: ``max_colour_rms`` removes a minority of outliers (10-17 % of a studio capture's CSPs at 60);
#: where it would drop more than this share, the cameras' colours disagree everywhere (colour
#: balance: the Pose2Sim demo's phones, 48 %; images too small to compare colours at: 96x72 with
#: 4 cameras, 73 %), and it keeps them all instead.
MOST_DROPPED = 0.3


def consistent_colours(points: SurfacePoints, max_rms: float) -> tuple[SurfacePoints, float]:
    """The CSPs whose colour variance is at most ``max_rms`` squared (grey levels), and the share
    dropped. A CSP one camera sees (variance inf) goes too: no second view confirms its colour.

    Why: under silhouette noise many bounding edges miss the surface (a ray through a boundary pixel
    that bulges out passes beside the object, kept by the other silhouettes that bulge too); their
    least-variance point still mixes background and far-apart texture, and its colour misleads every
    colour error that reads it (docs/csp.md, *Colour-consistent CSPs*)."""
    keep = [~(f["variance"] > max_rms**2) for f in points.frames]
    total = sum(len(k) for k in keep)
    return points.subset(keep), 1.0 - sum(int(k.sum()) for k in keep) / max(total, 1)


class BoundingEdgeCsp(Stage):
    """Exact image-based bounding edges and one minimum-colour-variance surface point per edge."""

    kind = "csp"
    name = "bounding-edge"
    Params = BoundingEdgeParams
    inputs = {"sequence": Port(MultiViewSequence)}
    outputs = {"points": Port(SurfacePoints, "CSPs and bounding edges of every frame")}

    def run(self, ctx: Context, sequence: MultiViewSequence) -> dict:
        options = self.params.model_dump(exclude={"max_colour_rms"})
        points = _extract_all(ctx, sequence, extract_csps, options)
        rms = self.params.max_colour_rms
        if rms > 0:
            kept, dropped = consistent_colours(points, rms)
            if dropped <= MOST_DROPPED:
                return {"points": kept}
            ctx.warn(
                f"max_colour_rms = {rms:g} would drop {100 * dropped:.0f} % of the CSPs (their cameras' colours "
                "differ by more than that, or one camera sees them), so all are kept: the cameras' colours differ "
                "across the capture (their colour balance; in small images a pixel spans too much texture); "
                "raise max_colour_rms, or set it to 0 to keep every CSP without this warning"
            )
        return {"points": points}


class VoxelSurfaceParams(Params):
    resolution: int = Field(96, ge=8, le=512, description="voxels along the longest side of the hull box")
    n_tests: int = Field(8, ge=1, description="points tested along the segment to a camera for visibility")
    outside_keeps: bool = Field(False, description="a voxel projecting outside an image is kept by that camera")


class VoxelSurfaceCsp(Stage):
    """Surface voxels of each frame's carved hull, coloured by the visible cameras (a baseline to compare)."""

    kind = "csp"
    name = "voxel-surface"
    Params = VoxelSurfaceParams
    inputs = {"sequence": Port(MultiViewSequence)}
    outputs = {"points": Port(SurfacePoints, "surface voxel centres of every frame")}

    def run(self, ctx: Context, sequence: MultiViewSequence) -> dict:
        return {"points": _extract_all(ctx, sequence, extract_voxel_surface_points, self.params.model_dump())}
