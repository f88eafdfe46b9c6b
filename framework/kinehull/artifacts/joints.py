"""Articulation points between parts: a centre per joint and, for a hinge, its axis."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record

#: A joint whose Eq. 8 mismatch (RMS over frames) exceeds this is reported by ``check()``.
RESIDUAL_WARN_MM = 20.0
#: How a hinge's point on its axis line was chosen; ``"none"`` for a ball joint (rank 3).
ANCHORS = ("anchor", "csp-centroids", "min-norm", "none", "csp-surface")  # csp-surface: joints/articulated-lm
AXIS_DRAW_M = 0.12  # half length of a drawn hinge axis


@dataclass(frozen=True, eq=False)
class Joint:
    """One articulation point, in the reference frame's world coordinates (metres).

    parent, child: part indices (rows of the RigidMotions it came from); centre (3,); axis (3,)
    unit hinge axis when rank is 2, else None; residual_mm: RMS over frames of the Eq. 8 mismatch
    ``|M_parent Y - M_child Y|``; rank: 2 (hinge: the point is fixed only along a line) or 3;
    singular_values (3,) descending, of the stacked Eq. 9 matrix; anchor: how a hinge's point on
    its line was chosen (see ``ANCHORS``); parent_name, child_name: optional part names.
    """

    name: str
    parent: int
    child: int
    centre: np.ndarray
    axis: np.ndarray | None
    residual_mm: float
    rank: int
    singular_values: np.ndarray
    anchor: str = "none"
    parent_name: str | None = None
    child_name: str | None = None

    def __post_init__(self) -> None:
        where = f"joint {self.name!r}"
        if not isinstance(self.parent, int | np.integer) or not isinstance(self.child, int | np.integer):
            raise ValueError(f"{where}: parent and child must be part indices (ints)")
        if self.parent < 0 or self.child < 0 or self.parent == self.child:
            raise ValueError(f"{where}: parent {self.parent} and child {self.child} must be two distinct parts >= 0")
        centre = np.asarray(self.centre, dtype=np.float64)
        if centre.shape != (3,) or not np.isfinite(centre).all():
            raise ValueError(f"{where}: centre must be 3 finite numbers, got {centre}")
        s = np.asarray(self.singular_values, dtype=np.float64)
        if s.shape != (3,) or not np.isfinite(s).all() or (s < 0).any() or (np.diff(s) > 0).any():
            raise ValueError(f"{where}: singular values must be 3 finite, non-negative, descending numbers, got {s}")
        if self.rank not in (2, 3):
            raise ValueError(f"{where}: rank must be 2 (hinge) or 3 (ball), got {self.rank}")
        if not np.isfinite(self.residual_mm) or self.residual_mm < 0:
            raise ValueError(f"{where}: residual must be a finite number >= 0 mm, got {self.residual_mm}")
        if self.anchor not in ANCHORS:
            raise ValueError(f"{where}: anchor {self.anchor!r} is none of {', '.join(ANCHORS)}")
        axis = None
        if self.rank == 2:
            if self.axis is None:
                raise ValueError(f"{where}: a rank-2 joint (hinge) needs its axis")
            axis = np.asarray(self.axis, dtype=np.float64)
            if axis.shape != (3,) or not np.isfinite(axis).all() or abs(np.linalg.norm(axis) - 1) > 1e-6:
                raise ValueError(f"{where}: the hinge axis must be a finite unit 3-vector, got {axis}")
            if self.anchor == "none":
                raise ValueError(f"{where}: a hinge must say how its point on the axis was chosen")
        elif self.axis is not None or self.anchor != "none":
            raise ValueError(f"{where}: a rank-3 (ball) joint has no axis and no anchor")
        object.__setattr__(self, "parent", int(self.parent))
        object.__setattr__(self, "child", int(self.child))
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "axis", axis)
        object.__setattr__(self, "singular_values", s)
        object.__setattr__(self, "residual_mm", float(self.residual_mm))

    @property
    def is_hinge(self) -> bool:
        return self.rank == 2


@dataclass(frozen=True, eq=False)
class Joints(Artifact):
    """joints: the articulation points found, in any order (names unique)."""

    type_name = "Joints"
    joints: tuple[Joint, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names repeat: {names}")

    def __len__(self) -> int:
        return len(self.joints)

    def __getitem__(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint {name!r} (joints: {', '.join(j.name for j in self.joints)})")

    def to_records(self) -> Iterator[Record]:
        keys = ("name", "parent", "child", "rank", "anchor", "parent_name", "child_name")
        meta = {"joints": [{k: getattr(j, k) for k in keys} for j in self.joints]}
        nan = np.full(3, np.nan)
        arrays = {
            "centres": np.array([j.centre for j in self.joints]).reshape(-1, 3),
            "axes": np.array([nan if j.axis is None else j.axis for j in self.joints]).reshape(-1, 3),
            "residual_mm": np.array([j.residual_mm for j in self.joints], dtype=np.float64),
            "singular_values": np.array([j.singular_values for j in self.joints]).reshape(-1, 3),
        }
        yield meta, arrays

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> Joints:
        m, a = records[0]
        joints = []
        for i, j in enumerate(m["joints"]):
            axis = a["axes"][i].copy()
            joints.append(
                Joint(
                    j["name"],
                    int(j["parent"]),
                    int(j["child"]),
                    a["centres"][i].copy(),
                    None if np.isnan(axis).all() else axis,
                    float(a["residual_mm"][i]),
                    int(j["rank"]),
                    a["singular_values"][i].copy(),
                    j["anchor"],
                    j["parent_name"],
                    j["child_name"],
                )
            )
        return cls(tuple(joints))

    def summary(self) -> str:
        if not self.joints:
            return "no joints"
        parts = [f"{j.name} ({'hinge' if j.is_hinge else 'ball'}, {j.residual_mm:.2g} mm)" for j in self.joints[:4]]
        more = f", +{len(self.joints) - 4} more" if len(self.joints) > 4 else ""
        return f"{len(self.joints)} joint(s): " + ", ".join(parts) + more

    def check(self) -> list[str]:
        out = []
        for j in self.joints:
            if j.residual_mm > RESIDUAL_WARN_MM:
                out.append(
                    f"joint {j.name!r}: the parts' motions disagree at the joint by {j.residual_mm:.1f} mm RMS "
                    f"(> {RESIDUAL_WARN_MM:g} mm): wrong motions, or the parts are not jointed"
                )
            if j.anchor == "min-norm":
                out.append(
                    f"joint {j.name!r}: hinge whose point along the axis is the min-norm one (no anchor given): "
                    "only its axis line is meaningful"
                )
        return out

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        if not self.joints:
            return
        centres = np.array([j.centre for j in self.joints])
        rec.log(f"{path}/centres", rr.Points3D(centres, labels=[j.name for j in self.joints], radii=0.012))
        hinges = [j for j in self.joints if j.axis is not None]
        if hinges:
            strips = [[j.centre - AXIS_DRAW_M * j.axis, j.centre + AXIS_DRAW_M * j.axis] for j in hinges]  # type: ignore[operator]
            rec.log(f"{path}/hinge_axes", rr.LineStrips3D(strips, labels=[j.name for j in hinges], radii=0.003))
