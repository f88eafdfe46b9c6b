"""Coloured surface points (CSPs) of one frame, as the aligner takes them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

MIN_CSPS = 6  # a 6-DOF fit from fewer points is under-determined in practice


@dataclass(frozen=True)
class CSPSet:
    """Coloured surface points of one frame.

    positions: (N, 3) float64 metres. colors: (N, 3) float64, 0..255.
    visible: (N, C) bool, camera ``j`` of that frame sees the point (its colour term counts).
    """

    positions: np.ndarray
    colors: np.ndarray
    visible: np.ndarray

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        col = np.asarray(self.colors, dtype=np.float64).reshape(-1, 3)
        vis = np.asarray(self.visible, dtype=bool)
        if vis.ndim != 2 or len(col) != len(pos) or len(vis) != len(pos):
            raise ValueError(
                f"CSPs: positions {pos.shape}, colors {col.shape}, visible {vis.shape}; expected (N, 3), (N, 3), (N, C)"
            )
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "colors", col)
        object.__setattr__(self, "visible", vis)

    def __len__(self) -> int:
        return len(self.positions)

    def usable(self) -> np.ndarray:
        """(N,) bool: finite position and colour, seen by at least one camera."""
        return np.isfinite(self.positions).all(1) & np.isfinite(self.colors).all(1) & self.visible.any(1)

    def subset(self, keep: np.ndarray) -> CSPSet:
        """The CSPs selected by a (N,) bool mask or an index array."""
        return CSPSet(self.positions[keep], self.colors[keep], self.visible[keep])

    def spread_subset(self, n: int) -> CSPSet:
        """``n`` CSPs evenly spaced through the set (all of them if it has no more than ``n``).

        CSPs come ordered by camera and contour, so an even stride samples every camera and every
        part of each contour; deterministic, no seed needed.
        """
        if n <= 0 or len(self) <= n:
            return self
        return self.subset(np.linspace(0, len(self) - 1, n).round().astype(np.intp))


def as_csps(obj: object) -> CSPSet:
    """A ``CSPSet`` from any object (or mapping) with ``positions``, ``colors`` and ``visible``."""
    if isinstance(obj, CSPSet):
        return obj
    get = obj.get if isinstance(obj, Mapping) else lambda k: getattr(obj, k, None)
    missing = [k for k in ("positions", "colors", "visible") if get(k) is None]
    if missing:
        raise TypeError(f"CSPs of type {type(obj).__name__} lack {missing}")
    return CSPSet(get("positions"), get("colors"), get("visible"))


def usable_csps(obj: object, n_cameras: int, label: str, min_csps: int = MIN_CSPS) -> CSPSet:
    """The usable CSPs of ``obj`` (see ``CSPSet.usable``) for a frame of ``n_cameras`` cameras.

    Raises ValueError naming the frame ``label`` when the visibility has the wrong camera count or
    fewer than ``min_csps`` CSPs are usable.
    """
    c = as_csps(obj)
    if c.visible.shape[1] != n_cameras:
        raise ValueError(f"frame {label}: CSP visibility has {c.visible.shape[1]} cameras, frame has {n_cameras}")
    ok = c.usable()
    if ok.sum() < min_csps:
        raise ValueError(
            f"frame {label}: only {int(ok.sum())} usable CSPs (finite and seen by a camera) "
            f"of {len(c)}; alignment needs at least {min_csps}"
        )
    return c.subset(ok)
