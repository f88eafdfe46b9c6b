"""From the stages' artifacts to what the error model takes: per frame, CSPs and images."""

from __future__ import annotations

from collections.abc import Sequence

from kinehull.artifacts import InMemoryFrames, MultiViewSequence, SurfacePoints
from kinehull.stage import StageError
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.frame_store import frame_images
from kinehull_plugins.aligner.frames import FrameImages


def frame_inputs(points: SurfacePoints, sequence: MultiViewSequence) -> tuple[list[CSPSet], list[FrameImages]]:
    """Per frame, the CSPs and the images that the error model (``part_point_errors``) takes."""
    csps = [CSPSet(f["positions"], f["colors"], f["visible"]) for f in points.frames]
    return csps, [frame_images(sequence, k) for k in range(len(sequence))]


def describe_capture(sequence: MultiViewSequence) -> str:
    """Which capture and frames a message is about: its folder when read from disk, then the frames."""
    names = sequence.frame_names
    frames = f"{len(names)} frame(s) {names[0]}..{names[-1]}"
    files = sequence.files
    if files is not None and files.images and files.images[0]:
        return f"capture {files.images[0][0].parents[2]} ({frames})"
    return f"the sequence ({frames})"


def sequence_inputs(
    points: SurfacePoints, sequence: MultiViewSequence, what: str
) -> tuple[list[CSPSet], list[FrameImages]]:
    """``frame_inputs`` for a stage (``what``) that needs the points of every frame, two at least:
    a StageError saying which otherwise."""
    F = len(sequence)
    if len(points) != F:
        raise StageError(f"{len(points)} frames of points for a sequence of {F} frames")
    if F < 2:
        raise StageError(f"{what} needs at least two frames")
    return frame_inputs(points, sequence)


def frames_subset(
    points: SurfacePoints, sequence: MultiViewSequence, keep: Sequence[int]
) -> tuple[SurfacePoints, MultiViewSequence]:
    """The frames ``keep`` (K indices, in the order given) of the CSPs and the images (held in memory)."""
    names = [points.frame_names[k] for k in keep]
    pts = SurfacePoints(tuple(points.frames[k] for k in keep), tuple(names), points.camera_names)
    seq = MultiViewSequence(sequence.rig, names, InMemoryFrames(tuple(sequence.frame(int(k)) for k in keep)))
    return pts, seq
