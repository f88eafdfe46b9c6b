"""A check of a recovered motion that does not trust the solver: do the moved CSPs land in the silhouettes?"""

from __future__ import annotations

import numpy as np

from kinehull.geometry.rigid import apply
from kinehull_plugins.hull.carving import sample_masks

from .csp_set import CSPSet
from .frames import FrameImages


def silhouette_agreement(csps: CSPSet, frame: FrameImages, M: np.ndarray, tolerance_px: float = 1.5) -> float:
    """Share of (CSP, camera) pairs whose point, moved by M (4, 4), projects within ``tolerance_px``
    of the frame's silhouette (off-image counts as outside). Near 1 for a right motion: every surface
    point lies inside every silhouette, seen or not."""
    if len(csps) == 0:
        return 0.0
    points = apply(M, csps.positions)
    inside = [
        sample_masks(cam, frame.masks[j], points, distance=frame.distance[j], tolerance_px=tolerance_px)
        for j, cam in enumerate(frame.cameras)
    ]
    return float(np.mean(inside))
