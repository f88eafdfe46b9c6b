"""Rigid motions of every part over a sequence."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.geometry.rigid import rotation_angle_deg


@dataclass(frozen=True, eq=False)
class RigidMotions(Artifact):
    """poses: (P, F, 4, 4) float64, part p at frame t relative to the reference frame,
    ``X_t = M[p, t] X_ref`` in world coordinates (metres); ``M[:, reference_frame]`` is identity.

    part_names (P,), frame_names (F,); residuals: (P, F) float64 final alignment cost per frame
    (NaN where not computed).
    """

    type_name = "RigidMotions"
    poses: np.ndarray
    part_names: tuple[str, ...]
    frame_names: tuple[str, ...]
    reference_frame: int
    residuals: np.ndarray

    def __post_init__(self) -> None:
        P, F = len(self.part_names), len(self.frame_names)
        if self.poses.shape != (P, F, 4, 4):
            raise ValueError(f"poses have shape {self.poses.shape}, expected ({P}, {F}, 4, 4)")
        if self.residuals.shape != (P, F):
            raise ValueError(f"residuals have shape {self.residuals.shape}, expected ({P}, {F})")
        if not 0 <= self.reference_frame < F:
            raise ValueError(f"reference frame {self.reference_frame} outside 0..{F - 1}")
        object.__setattr__(self, "part_names", tuple(self.part_names))
        object.__setattr__(self, "frame_names", tuple(self.frame_names))

    def to_records(self) -> Iterator[Record]:
        yield (
            {
                "part_names": list(self.part_names),
                "frame_names": list(self.frame_names),
                "reference_frame": self.reference_frame,
            },
            {"poses": self.poses, "residuals": self.residuals},
        )

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> RigidMotions:
        m, a = records[0]
        return cls(
            a["poses"].copy(),
            tuple(m["part_names"]),
            tuple(m["frame_names"]),
            int(m["reference_frame"]),
            a["residuals"].copy(),
        )

    def to_json(self) -> dict:
        """The ``motions.json`` layout: per part, per frame, the row-major 4x4 pose."""
        return {
            "convention": "X_t = M_t X_ref, world coordinates, metres, row-major 4x4",
            "reference_frame": self.reference_frame,
            "reference_frame_name": self.frame_names[self.reference_frame],
            "frames": list(self.frame_names),
            "parts": {p: [m.ravel().tolist() for m in self.poses[i]] for i, p in enumerate(self.part_names)},
        }

    def summary(self) -> str:
        angles = rotation_angle_deg(self.poses[..., :3, :3])
        return (
            f"{len(self.part_names)} part(s) x {len(self.frame_names)} frames, reference {self.reference_frame}, "
            f"max rotation {angles.max():.1f} deg, max translation "
            f"{np.linalg.norm(self.poses[..., :3, 3], axis=-1).max() * 1000:.0f} mm"
        )

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        for i, part in enumerate(self.part_names):
            for k in range(len(self.frame_names)):
                rec.set_time("frame", sequence=k)
                M = self.poses[i, k]
                rec.log(
                    f"{path}/{part}", rr.Transform3D(translation=M[:3, 3], mat3x3=M[:3, :3]), rr.TransformAxes3D(0.2)
                )
                if np.isfinite(self.residuals[i, k]):
                    rec.log(f"{path}/{part}/residual", rr.Scalars(float(self.residuals[i, k])))
