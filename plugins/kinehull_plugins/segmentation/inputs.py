"""From the stages' artifacts to what the error model takes: per frame, CSPs and images."""

from __future__ import annotations

import numpy as np

from kinehull.artifacts import MultiViewSequence, SurfacePoints
from kinehull_plugins.aligner.csp_set import CSPSet
from kinehull_plugins.aligner.frames import FrameImages


def frame_inputs(points: SurfacePoints, sequence: MultiViewSequence) -> tuple[list[CSPSet], list[FrameImages]]:
    """Per frame, the CSPs and the images that the error model (``part_point_errors``) takes."""
    csps = [CSPSet(f["positions"], f["colors"], f["visible"]) for f in points.frames]
    frames = []
    for k, name in enumerate(sequence.frame_names):
        views = sequence.frame(k)
        frames.append(FrameImages(sequence.rig.cameras, np.stack(views.images), np.stack(views.masks), name))
    return csps, frames
