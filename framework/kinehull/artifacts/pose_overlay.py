"""A tracked model drawn over a capture's camera images: its skeleton and its parts' points, per frame."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.body_model import PART_COLORS
from kinehull.artifacts.codec import Record
from kinehull.artifacts.rig import CameraRig
from kinehull.artifacts.sequence import preview_rig


@dataclass(frozen=True, eq=False)
class PoseOverlay(Artifact):
    """images: the entity, from the run's root, where the sequence whose images this is drawn over
    was drawn (its ``node/port``); rig: that sequence's cameras (C); frame_names (F,); points
    (F, N, 3) float32 world positions of the model's drawn points and part (N,) their part index
    (their colour); bones (F, B, 2, 3) float32 world skeleton segments; joints (F, J, 3) float32
    world joint centres.

    Drawn (``log_rerun``): over each camera's image (``<images>/cameras/<camera>/image/tracked``)
    the points, bones and joints projected, and the points in 3D under its own entity.
    """

    type_name = "PoseOverlay"
    images: str
    rig: CameraRig
    frame_names: tuple[str, ...]
    points: np.ndarray
    part: np.ndarray
    bones: np.ndarray
    joints: np.ndarray

    def __post_init__(self) -> None:
        F = len(self.frame_names)
        points, bones, joints = (np.asarray(a, dtype=np.float32) for a in (self.points, self.bones, self.joints))
        part = np.asarray(self.part, dtype=np.int32)
        if points.ndim != 3 or points.shape[::2] != (F, 3) or part.shape != points.shape[1:2]:
            raise ValueError(f"points {points.shape} and part {part.shape} must be (F={F}, N, 3) and (N,)")
        if bones.ndim != 4 or bones.shape[0] != F or bones.shape[2:] != (2, 3):
            raise ValueError(f"bones have shape {bones.shape}, expected ({F}, B, 2, 3)")
        if joints.ndim != 3 or joints.shape[::2] != (F, 3):
            raise ValueError(f"joints have shape {joints.shape}, expected ({F}, J, 3)")
        object.__setattr__(self, "frame_names", tuple(self.frame_names))
        for name, value in (("points", points), ("part", part), ("bones", bones), ("joints", joints)):
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.frame_names)

    def to_records(self) -> Iterator[Record]:
        yield from (({"part": "rig", **m}, a) for m, a in self.rig.to_records())
        meta = {"part": "overlay", "images": self.images, "frame_names": list(self.frame_names)}
        yield meta, {"points": self.points, "part": self.part, "bones": self.bones, "joints": self.joints}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> PoseOverlay:
        rig = CameraRig.from_records([records[0]])
        m, a = records[1]
        return cls(m["images"], rig, tuple(m["frame_names"]), a["points"], a["part"], a["bones"], a["joints"])

    def summary(self) -> str:
        n, b = self.points.shape[1], self.bones.shape[1]
        return f"{len(self)} frames of {n} model points and {b} bones over {self.images}"

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        # ``path`` is ``[prefix/]node/port`` (the recorder's layout): the sequence's entity sits
        # under the same prefix, so a run drawn beside others (compare) still finds its images.
        root = path.split("/")[:-2]
        F, N = self.points.shape[:2]
        B, J = self.bones.shape[1], self.joints.shape[1]
        colors = PART_COLORS[self.part % len(PART_COLORS)]
        times = [rr.TimeColumn("frame", sequence=np.arange(F))]
        rec.log(f"{path}/parts", rr.Points3D.from_fields(colors=colors, radii=0.004), static=True)
        rec.send_columns(
            f"{path}/parts", times, rr.Points3D.columns(positions=self.points.reshape(-1, 3)).partition([N] * F)
        )
        for cam in preview_rig(self.rig).cameras:
            base = "/".join([*root, self.images, "cameras", cam.name, "image", "tracked"])
            rec.log(f"{base}/parts", rr.Points2D.from_fields(colors=colors, radii=1.0), static=True)
            rec.log(f"{base}/skeleton", rr.LineStrips2D.from_fields(colors=[255, 255, 255], radii=1.0), static=True)
            rec.log(f"{base}/joints", rr.Points2D.from_fields(colors=[255, 230, 0], radii=2.5), static=True)
            # The viewer's pixel (i, j) spans [i, i + 1]: a camera's pixel centres are at integers.
            parts = cam.project(self.points.reshape(-1, 3)) + 0.5
            strips = (cam.project(self.bones.reshape(-1, 3)) + 0.5).reshape(F * B, 2, 2).astype(np.float32)
            joints = cam.project(self.joints.reshape(-1, 3)) + 0.5
            rec.send_columns(f"{base}/parts", times, rr.Points2D.columns(positions=parts).partition([N] * F))
            rec.send_columns(f"{base}/skeleton", times, rr.LineStrips2D.columns(strips=strips).partition([B] * F))
            rec.send_columns(f"{base}/joints", times, rr.Points2D.columns(positions=joints).partition([J] * F))
