"""Camera rig artifact: the calibrated cameras of a capture."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.geometry.camera import Camera


@dataclass(frozen=True, eq=False)
class CameraRig(Artifact):
    """cameras: the calibrated cameras, in dataset order."""

    type_name = "CameraRig"
    cameras: tuple[Camera, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if not self.cameras:
            raise ValueError("a camera rig needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names are not unique: {names}")

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def to_records(self) -> Iterator[Record]:
        cams = self.cameras
        yield (
            {"names": self.names, "sizes": [[c.width, c.height] for c in cams]},
            {
                "K": np.stack([c.K for c in cams]),
                "R": np.stack([c.R for c in cams]),
                "T": np.stack([c.T for c in cams]),
                "dist": np.stack([c.dist for c in cams]),
            },
        )

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> CameraRig:
        meta, a = records[0]
        return cls(
            tuple(
                Camera(n, w, h, a["K"][i], a["R"][i], a["T"][i], a["dist"][i])
                for i, (n, (w, h)) in enumerate(zip(meta["names"], meta["sizes"]))
            )
        )

    def summary(self) -> str:
        sizes = sorted({f"{c.width}x{c.height}" for c in self.cameras})
        return f"{len(self.cameras)} cameras ({', '.join(sizes)})"

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        for cam in self.cameras:
            rec.log(
                f"{path}/{cam.name}",
                rr.Transform3D(translation=cam.center, mat3x3=cam.R.T),
                rr.Pinhole(image_from_camera=cam.K, width=cam.width, height=cam.height),
                static=True,
            )
