"""A tracked motion: per frame the kinematic tree's pose vector, and what follows from it."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.geometry.kinematics import KinematicTree

#: ``check()`` names the frames where a limb's fit error exceeds this multiple of its clip median
#: (a lost limb's error jumps: its points leave the silhouettes).
ERROR_JUMP = 2.0


@dataclass(frozen=True, eq=False)
class Poses(Artifact):
    """tree: the skeleton (P parts, J joints); frame_names (F,); params (F, n_dof) pose vectors
    (``KinematicTree`` layout: root rotation vector, root translation in metres, then per joint a
    rotation vector or a hinge angle, radians); limb_names (L,) and limb_error (F, L): RMS fit error
    of each limb's model points (colour units, NaN where not fitted); fps: frames per second, or
    None; ends (P, 3): each leaf part's distal tip in its part frame (NaN rows for the others), for
    drawing and the BVH End Sites; method: how the poses were found; recoveries: (frame index, limb
    name) of each lost limb the tracker re-acquired, in frame order.

    Derived: ``part_poses`` (F, P, 4, 4) part-to-world, ``joint_positions`` (F, J, 3) world.
    """

    type_name = "Poses"
    tree: KinematicTree
    frame_names: tuple[str, ...]
    params: np.ndarray
    limb_names: tuple[str, ...]
    limb_error: np.ndarray
    fps: float | None
    ends: np.ndarray
    method: str = ""
    recoveries: tuple[tuple[int, str], ...] = ()

    def __post_init__(self) -> None:
        F, L, P = len(self.frame_names), len(self.limb_names), len(self.tree.part_names)
        params = np.asarray(self.params, dtype=np.float64)
        if params.shape != (F, self.tree.n_dof):
            raise ValueError(f"params have shape {params.shape}, expected ({F}, {self.tree.n_dof})")
        err = np.asarray(self.limb_error, dtype=np.float64)
        if err.shape != (F, L):
            raise ValueError(f"limb errors have shape {err.shape}, expected ({F}, {L})")
        ends = np.asarray(self.ends, dtype=np.float64)
        if ends.shape != (P, 3):
            raise ValueError(f"ends have shape {ends.shape}, expected ({P}, 3)")
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number or None, got {self.fps}")
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "limb_error", err)
        object.__setattr__(self, "ends", ends)
        object.__setattr__(self, "frame_names", tuple(self.frame_names))
        object.__setattr__(self, "limb_names", tuple(self.limb_names))
        object.__setattr__(self, "fps", None if self.fps is None else float(self.fps))
        recoveries = tuple((int(k), str(limb)) for k, limb in self.recoveries)
        for k, limb in recoveries:
            if not 0 <= k < F or limb not in self.limb_names:
                raise ValueError(f"recovery ({k}, {limb!r}) names no frame (0..{F - 1}) or limb {self.limb_names}")
        object.__setattr__(self, "recoveries", recoveries)

    def __len__(self) -> int:
        return len(self.frame_names)

    @property
    def part_poses(self) -> np.ndarray:
        """(F, P, 4, 4) part-to-world motions."""
        return self.tree.forward(self.params.reshape(-1, self.tree.n_dof))

    @property
    def joint_positions(self) -> np.ndarray:
        """(F, J, 3) world joint centres (metres)."""
        return self.tree.joint_centres(self.params.reshape(-1, self.tree.n_dof))

    def end_positions(self) -> tuple[list[int], np.ndarray]:
        """The leaf parts with a tip and their (F, E, 3) world tip positions."""
        leaves = [p for p in range(len(self.tree.part_names)) if np.isfinite(self.ends[p]).all()]
        T = self.part_poses[:, leaves]
        return leaves, np.einsum("fpij,pj->fpi", T[..., :3, :3], self.ends[leaves]) + T[..., :3, 3]

    def bone_segments(self) -> np.ndarray:
        """(F, B, 2, 3) the skeleton's bones in the world: each joint's parent origin to its child's
        origin, then each leaf part's origin to its tip."""
        origins = self.part_poses[..., :3, 3]  # (F, P, 3)
        leaves, tips = self.end_positions()
        starts = origins[:, [*self.tree.parents, *leaves]]
        ends = np.concatenate([origins[:, list(self.tree.children)], tips], axis=1)
        return np.stack([starts, ends], axis=2)

    # --- records -----------------------------------------------------------------------------------
    def to_records(self) -> Iterator[Record]:
        meta = {
            "tree": self.tree.to_dict(),
            "frame_names": list(self.frame_names),
            "limb_names": list(self.limb_names),
            "fps": self.fps,
            "method": self.method,
            "recoveries": [[k, limb] for k, limb in self.recoveries],
        }
        yield meta, {"params": self.params, "limb_error": self.limb_error, "ends": self.ends}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> Poses:
        m, a = records[0]
        return cls(
            KinematicTree.from_dict(m["tree"]),
            tuple(m["frame_names"]),
            a["params"].copy(),
            tuple(m["limb_names"]),
            a["limb_error"].copy(),
            m["fps"],
            a["ends"].copy(),
            m["method"],
            tuple((k, limb) for k, limb in m.get("recoveries", ())),  # files before recoveries: none
        )

    def to_json(self) -> dict:
        """The ``poses.json`` layout (world coordinates: metres, Z up; angles in radians)."""
        J = self.joint_positions
        dof = self.params.T
        return {
            "format": "kinehull-poses",
            "units": "metres, radians; world axes (Z up)",
            "fps": self.fps,
            "method": self.method,
            "frames": list(self.frame_names),
            "joints": {name: J[:, j].tolist() for j, name in enumerate(self.tree.joint_names)},
            "dof": {name: dof[k].tolist() for k, name in enumerate(self.tree.dof_names())},
            "limb_error": {name: self.limb_error[:, i].tolist() for i, name in enumerate(self.limb_names)},
            "recoveries": [{"frame": self.frame_names[k], "limb": limb} for k, limb in self.recoveries],
        }

    # --- reporting ---------------------------------------------------------------------------------
    def summary(self) -> str:
        err = np.nanmean(self.limb_error, axis=0) if np.isfinite(self.limb_error).any() else []
        worst = ""
        if len(err):
            i = int(np.nanargmax(err))
            worst = f", worst limb {self.limb_names[i]} (mean error {err[i]:.1f})"
        fps = f" at {self.fps:g} fps" if self.fps else ""
        rec = f", {len(self.recoveries)} recovered limb(s)" if self.recoveries else ""
        return f"{len(self)} frames of {self.tree.n_dof} DOF{fps} ({self.method or 'poses'}){worst}{rec}"

    def check(self) -> list[str]:
        out = []
        bad = np.flatnonzero(~np.isfinite(self.params).all(axis=1))
        if len(bad):
            out.append(f"{len(bad)} frame(s) without a pose: {', '.join(self.frame_names[k] for k in bad[:10])}")
        for i, name in enumerate(self.limb_names):
            e = self.limb_error[:, i]
            if not np.isfinite(e).any():
                continue
            jump = np.flatnonzero(e > ERROR_JUMP * np.nanmedian(e))
            if len(jump):
                frames = ", ".join(self.frame_names[k] for k in jump[:10])
                out.append(
                    f"limb {name!r}: fit error above {ERROR_JUMP:g}x its median in {len(jump)} frame(s) "
                    f"({frames}): probably lost there"
                )
        return out

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        """Per frame the skeleton (one strip per joint, parent origin to child origin, and each leaf
        to its tip) and the joints; per limb its fit error as a time series; each recovery a
        warning in the ``recoveries`` log and a cross on its limb's error series
        (``recovered/<limb>``, beside ``limb_error/<limb>``)."""
        for limb in sorted({limb for _, limb in self.recoveries}):
            style = rr.SeriesPoints(colors=[255, 60, 60], markers="cross", marker_sizes=6.0, names=f"{limb} recovered")
            rec.log(f"{path}/recovered/{limb}", style, static=True)
        for k, limb in self.recoveries:
            rec.set_time("frame", sequence=k)
            rec.log(f"{path}/recoveries", rr.TextLog(f"frame {self.frame_names[k]}: {limb} re-acquired", level="WARN"))
            error = self.limb_error[k, self.limb_names.index(limb)]
            if np.isfinite(error):
                rec.log(f"{path}/recovered/{limb}", rr.Scalars(float(error)))
        bones = self.bone_segments()
        joints = self.joint_positions
        for k in range(len(self)):
            rec.set_time("frame", sequence=k)
            rec.log(f"{path}/skeleton", rr.LineStrips3D(bones[k], radii=0.006))
            rec.log(f"{path}/joints", rr.Points3D(joints[k], radii=0.015, labels=list(self.tree.joint_names)))
            for i, name in enumerate(self.limb_names):
                if np.isfinite(self.limb_error[k, i]):
                    rec.log(f"{path}/limb_error/{name}", rr.Scalars(float(self.limb_error[k, i])))
