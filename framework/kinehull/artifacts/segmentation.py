"""A segmentation of every frame's surface points into rigid parts (paper §3.1)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.artifacts.points import SurfacePoints

#: The label of a point assigned to no part ("neither", N in the paper's Eq. 7).
NEITHER = -1
#: ``check()`` warns when more than this share of a frame's points is labelled NEITHER.
MAX_NEITHER_SHARE = 0.5
_NEITHER_COLOR = (150, 150, 150)
_PART_COLORS = np.array(
    [[230, 80, 60], [60, 130, 230], [80, 190, 90], [240, 190, 40], [170, 90, 210], [40, 200, 200]], np.uint8
)


@dataclass(frozen=True, eq=False)
class Segmentation(Artifact):
    """labels: per frame (N_t,) int16, the part index (0..P-1) of every point of the ``SurfacePoints``
    it labels, in their row order, or ``NEITHER`` (-1); positions: per frame (N_t, 3) float64, those
    points' positions (metres; a copy kept so the segmentation draws itself); part_names (P,);
    frame_names (F,).

    Build it with ``for_points`` from the ``SurfacePoints`` it labels; ``check_points`` checks it
    against one (same frame count, same points per frame, same positions).
    """

    type_name = "Segmentation"
    labels: tuple[np.ndarray, ...]
    positions: tuple[np.ndarray, ...]
    part_names: tuple[str, ...]
    frame_names: tuple[str, ...]

    def __post_init__(self) -> None:
        P = len(self.part_names)
        if P < 1 or len(set(self.part_names)) != P:
            raise ValueError(f"a segmentation needs one or more distinct part names, got {self.part_names}")
        F = len(self.frame_names)
        if len(self.labels) != F or len(self.positions) != F:
            raise ValueError(
                f"{len(self.labels)} frames of labels and {len(self.positions)} of positions for {F} frame names"
            )
        labels, positions = [], []
        for name, lab, pos in zip(self.frame_names, self.labels, self.positions):
            a = np.asarray(lab)
            x = np.asarray(pos, dtype=np.float64)
            if x.shape != (len(a), 3):
                raise ValueError(f"frame {name!r}: positions are {x.shape} for {len(a)} labels, expected ({len(a)}, 3)")
            positions.append(x)
            if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"frame {name!r}: labels are {a.shape} {a.dtype}, expected (N,) integers")
            if len(a) and (a.min() < NEITHER or a.max() >= P):
                raise ValueError(f"frame {name!r}: labels outside {NEITHER}..{P - 1} for {P} part(s)")
            a = a.astype(np.int16)
            a.flags.writeable = False
            labels.append(a)
        object.__setattr__(self, "labels", tuple(labels))
        object.__setattr__(self, "positions", tuple(positions))
        object.__setattr__(self, "part_names", tuple(self.part_names))
        object.__setattr__(self, "frame_names", tuple(self.frame_names))

    @classmethod
    def for_points(cls, points: SurfacePoints, labels: Sequence[np.ndarray], part_names: Sequence[str]) -> Segmentation:
        """A segmentation of ``points``, checked against it (``check_points``)."""
        if len(labels) != len(points):
            raise ValueError(f"{len(labels)} frames of labels for surface points of {len(points)} frames")
        for name, lab, n in zip(points.frame_names, labels, points.counts()):
            if len(lab) != n:
                raise ValueError(f"frame {name!r}: {len(lab)} labels for {n} surface points")
        positions = tuple(f["positions"] for f in points.frames)
        return cls(tuple(labels), positions, tuple(part_names), tuple(points.frame_names))

    def check_points(self, points: SurfacePoints) -> None:
        """Raise ValueError unless this labels ``points``: same frames, points per frame and positions."""
        if len(points) != len(self.labels):
            raise ValueError(f"segmentation of {len(self.labels)} frames for surface points of {len(points)}")
        for name, lab, pos, f in zip(self.frame_names, self.labels, self.positions, points.frames):
            if len(lab) != len(f["positions"]):
                raise ValueError(f"frame {name!r}: {len(lab)} labels for {len(f['positions'])} surface points")
            if not np.array_equal(pos, f["positions"]):
                raise ValueError(f"frame {name!r}: the segmentation labels other surface points (positions differ)")

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    def counts(self) -> np.ndarray:
        """(F, P + 1) int: points of every part per frame, the last column NEITHER."""
        P = self.n_parts
        return np.stack([np.bincount(np.where(a == NEITHER, P, a), minlength=P + 1) for a in self.labels])

    def to_records(self) -> Iterator[Record]:
        yield {"part_names": list(self.part_names), "frame_names": list(self.frame_names)}, {}
        for k, (lab, pos) in enumerate(zip(self.labels, self.positions)):
            yield {"frame": k}, {"labels": lab, "positions": pos}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> Segmentation:
        head = records[0][0]
        frames = sorted(records[1:], key=lambda r: r[0]["frame"])
        return cls(
            tuple(a["labels"].copy() for _, a in frames),
            tuple(a["positions"].copy() for _, a in frames),
            tuple(head["part_names"]),
            tuple(head["frame_names"]),
        )

    def summary(self) -> str:
        c = self.counts().sum(0)
        total = max(int(c.sum()), 1)
        parts = ", ".join(f"{n} {c[i] / total:.0%}" for i, n in enumerate(self.part_names))
        head = f"{self.n_parts} part(s) over {len(self.labels)} frames, {int(c.sum())} points"
        return f"{head}: {parts}, neither {c[-1] / total:.0%}"

    def check(self) -> list[str]:
        c = self.counts()
        out = [f"part {n!r} has no points in any frame" for i, n in enumerate(self.part_names) if c[:, i].sum() == 0]
        share = c[:, -1] / np.maximum(c.sum(1), 1)
        high = [f"{self.frame_names[k]} ({share[k]:.0%})" for k in np.flatnonzero(share > MAX_NEITHER_SHARE)]
        if high:
            shown = ", ".join(high[:5]) + (" ..." if len(high) > 5 else "")
            out.append(f"more than {MAX_NEITHER_SHARE:.0%} of the points are in no part in frame(s) {shown}")
        return out

    def colors(self, frame: int) -> np.ndarray:
        """(N_t, 3) uint8 display colour of each point of ``frame``: one per part, grey for NEITHER."""
        lab = self.labels[frame]
        out = _PART_COLORS[np.maximum(lab, 0) % len(_PART_COLORS)]
        out[lab == NEITHER] = _NEITHER_COLOR
        return out

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        """Per frame: the points coloured by part (grey: neither) and each part's point count."""
        c = self.counts()
        for k, pos in enumerate(self.positions):
            rec.set_time("frame", sequence=k)
            rec.log(f"{path}/points", rr.Points3D(pos, colors=self.colors(k), radii=0.004))
            for i, name in enumerate((*self.part_names, "neither")):
                rec.log(f"{path}/counts/{name}", rr.Scalars(float(c[k, i])))
