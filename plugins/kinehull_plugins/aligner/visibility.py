"""Which cameras of another frame a moved CSP's colour term may use, and its colour weights there."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinehull.geometry.camera import Camera
from kinehull.geometry.rigid import apply

from .csp_set import CSPSet
from .error_model import color_weights
from .frames import FrameImages

VISIBILITY = ("transfer", "source")


def transfer_visibility(csps: CSPSet, source: Sequence[Camera], target: Sequence[Camera], M: np.ndarray) -> np.ndarray:
    """(N, C_target) bool: the cameras of the target frame to use for the colour term of CSPs moved by M.

    Source visibility is kept for the cameras (paired by index) that still face the moved point:
    a pseudo-normal (mean direction to the cameras that saw it) is rotated by M and a camera
    is dropped once it views it at more than 80 degrees. Conservative: no camera is added, since
    occlusion in the target frame is unknown.
    """
    X = csps.positions
    src_c = np.stack([c.center for c in source])  # (C, 3)
    to_cam = src_c[None] - X[:, None]
    to_cam /= np.linalg.norm(to_cam, axis=2, keepdims=True)
    n = (to_cam * csps.visible[..., None]).sum(1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    Y = apply(M, X)
    n2 = n @ M[:3, :3].T
    tgt_c = np.stack([c.center for c in target])
    d2 = tgt_c[None] - Y[:, None]
    d2 /= np.linalg.norm(d2, axis=2, keepdims=True)
    facing = np.einsum("nck,nk->nc", d2, n2) > np.cos(np.radians(80.0))
    C = min(len(source), len(target))
    out = np.zeros((len(X), len(target)), dtype=bool)
    out[:, :C] = csps.visible[:, :C] & facing[:, :C]
    return out


def pair_weights(
    csps: CSPSet, source: FrameImages, target: FrameImages, M: np.ndarray, tau: float, visibility: str
) -> np.ndarray:
    """(N, C_target) colour weights of CSPs of ``source`` moved by M into ``target``.

    visibility: ``"transfer"`` (see ``transfer_visibility``) or ``"source"`` (visible flags as given).
    """
    if visibility == "source":
        vis = csps.visible
    elif visibility == "transfer":
        vis = transfer_visibility(csps, source.cameras, target.cameras, M)
    else:
        raise ValueError(f"visibility must be one of {VISIBILITY}, not {visibility!r}")
    return color_weights(apply(M, csps.positions), vis, target, tau)
