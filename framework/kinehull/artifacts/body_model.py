"""The articulated body model (paper §3.4): a kinematic tree and, per part, its coloured surface points.

Files (``write_model`` / ``read_model``; format in docs/body_model.md)::

    model.json   {"format": "kinehull-body-model", "format_version": 1, "tree": KinematicTree.to_dict(),
                  "dof_names": [...], "reference_pose": [...], "frame_name": "...",
                  "joint_residuals_mm": [...], "part_points": [N_0, ..., N_P-1], "n_cameras": C,
                  "light": "none" | "lambert" | ... | "unknown"}
    model.npz    points (N, 3) float64 and colors (N, 3) float32, the parts' rows one after another
                 in part order (np.load with allow_pickle=False)
"""

from __future__ import annotations

import json
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.geometry.kinematics import KinematicTree

FORMAT = "kinehull-body-model"
FORMAT_VERSION = 1
MODEL_JSON, MODEL_NPZ = "model.json", "model.npz"
#: ``check()`` warns about a joint whose fit residual (Eq. 8 RMS) exceeds this.
RESIDUAL_WARN_MM = 20.0
#: ``check()`` warns about a part with fewer surface points than this.
MIN_PART_POINTS = 20
#: ``BodyModel.light`` when it is not known: a real acquisition, or a file written before it was recorded.
UNKNOWN_LIGHT = "unknown"
#: A colour per part index (the body model's 9 parts; the tracked model over the images uses them too).
PART_COLORS = np.array(
    [[200, 200, 200], [230, 80, 60], [240, 150, 60], [60, 130, 230], [60, 200, 230], [80, 190, 90], [170, 230, 90],
     [170, 90, 210], [230, 120, 200]],
    np.uint8,
)  # fmt: skip


class ModelFileError(ValueError):
    """A model file that is missing, truncated, malformed or disagrees with its companion file."""


@dataclass(frozen=True, eq=False)
class BodyModel(Artifact):
    """tree: the estimated kinematic tree (offsets, hinge axes); points (P,) of (N_p, 3) float64 CSP
    positions in the part's frame (origin its proximal joint centre, the root's the torso origin;
    axes the world axes of the reference pose); colors (P,) of (N_p, 3) float32 in 0..255;
    reference_pose (n_dof,): the pose that puts the model where the reference capture's frame had
    it (root rotation 0, root translation the torso origin, joint rotations 0); frame_name: that
    frame; joint_residuals_mm (J,): each joint's fit residual; n_cameras: how many cameras the
    reference capture had (0: not recorded, files written before it was), so that a tracker can
    tell a capture with fewer; light: the light its colours were seen under, the studio's light
    setting of the reference capture (``"none"``: pure albedo, ``"lambert"``) or ``UNKNOWN_LIGHT``,
    so that a tracker's run can tell a capture lit otherwise (the colours cannot follow a change
    of shading)."""

    type_name = "BodyModel"
    tree: KinematicTree
    points: tuple[np.ndarray, ...]
    colors: tuple[np.ndarray, ...]
    reference_pose: np.ndarray
    frame_name: str
    joint_residuals_mm: np.ndarray
    n_cameras: int = 0
    light: str = UNKNOWN_LIGHT

    def __post_init__(self) -> None:
        P, J = len(self.tree.part_names), len(self.tree.joint_names)
        if len(self.points) != P or len(self.colors) != P:
            raise ValueError(f"{len(self.points)} point sets and {len(self.colors)} colour sets for {P} parts")
        points, colors = [], []
        for name, x, c in zip(self.tree.part_names, self.points, self.colors):
            x = np.asarray(x, dtype=np.float64)
            c = np.asarray(c, dtype=np.float32)
            if x.ndim != 2 or x.shape[1] != 3 or not np.isfinite(x).all():
                raise ValueError(f"part {name!r}: points must be (N, 3) finite, got {x.shape}")
            if c.shape != x.shape or not np.isfinite(c).all() or (c < 0).any() or (c > 255).any():
                raise ValueError(f"part {name!r}: colors must be {x.shape} in 0..255, got {c.shape}")
            points.append(x)
            colors.append(c)
        pose = np.asarray(self.reference_pose, dtype=np.float64)
        if pose.shape != (self.tree.n_dof,) or not np.isfinite(pose).all():
            raise ValueError(f"reference pose must be ({self.tree.n_dof},) finite, got {pose.shape}")
        res = np.asarray(self.joint_residuals_mm, dtype=np.float64)
        if res.shape != (J,) or not np.isfinite(res).all() or (res < 0).any():
            raise ValueError(f"joint residuals must be ({J},) finite numbers >= 0 mm, got {res}")
        object.__setattr__(self, "points", tuple(points))
        object.__setattr__(self, "colors", tuple(colors))
        object.__setattr__(self, "reference_pose", pose)
        object.__setattr__(self, "joint_residuals_mm", res)
        object.__setattr__(self, "frame_name", str(self.frame_name))
        if int(self.n_cameras) < 0:
            raise ValueError(f"n_cameras must be >= 0 (0: not recorded), got {self.n_cameras}")
        object.__setattr__(self, "n_cameras", int(self.n_cameras))
        if not isinstance(self.light, str) or not self.light:
            raise ValueError(f"light must be a non-empty name ({UNKNOWN_LIGHT!r}: not known), got {self.light!r}")

    @property
    def part_names(self) -> tuple[str, ...]:
        return self.tree.part_names

    def counts(self) -> np.ndarray:
        """(P,) int: surface points per part."""
        return np.array([len(x) for x in self.points], dtype=np.int64)

    def world_points(self, pose: np.ndarray | None = None) -> list[np.ndarray]:
        """Per part (N_p, 3) world positions at ``pose`` (n_dof,) (default the reference pose)."""
        T = self.tree.forward(self.reference_pose if pose is None else pose)
        return [x @ T[p, :3, :3].T + T[p, :3, 3] for p, x in enumerate(self.points)]

    # --- plain values ------------------------------------------------------------------------------
    def header(self) -> dict[str, Any]:
        """The JSON part of the model (everything but the points and colours)."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "tree": self.tree.to_dict(),
            "dof_names": self.tree.dof_names(),
            "reference_pose": self.reference_pose.tolist(),
            "frame_name": self.frame_name,
            "joint_residuals_mm": self.joint_residuals_mm.tolist(),
            "part_points": self.counts().tolist(),
            "n_cameras": self.n_cameras,
            "light": self.light,
        }

    @classmethod
    def from_parts(cls, header: dict[str, Any], points: np.ndarray, colors: np.ndarray) -> BodyModel:
        """The model of a ``header()`` and the concatenated (N, 3) points and colours; raises
        ValueError naming what disagrees."""
        if header.get("format") != FORMAT:
            raise ValueError(f"not a body model (format {header.get('format')!r}, expected {FORMAT!r})")
        if header.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"body model format version {header.get('format_version')!r}; this reads {FORMAT_VERSION}")
        try:
            tree = KinematicTree.from_dict(header["tree"])
            counts = [int(n) for n in header["part_points"]]
            pose, frame, res = header["reference_pose"], header["frame_name"], header["joint_residuals_mm"]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"body model header lacks or garbles {exc}") from None
        if len(counts) != len(tree.part_names) or min(counts, default=0) < 0:
            raise ValueError(f"part_points {counts} do not give a count >= 0 for each of {len(tree.part_names)} parts")
        if points.shape != (sum(counts), 3) or colors.shape != points.shape:
            raise ValueError(
                f"points {points.shape} and colors {colors.shape}, but the header's parts hold {sum(counts)} points"
            )
        cuts = np.cumsum(counts)[:-1]
        # n_cameras and light are absent from files written before they were recorded
        cameras, light = int(header.get("n_cameras", 0)), header.get("light", UNKNOWN_LIGHT)
        parts = tuple(np.split(points, cuts)), tuple(np.split(colors, cuts))
        return cls(tree, *parts, np.asarray(pose), frame, np.asarray(res), cameras, light)

    def to_records(self) -> Iterator[Record]:
        yield self.header(), {"points": np.concatenate(self.points), "colors": np.concatenate(self.colors)}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> BodyModel:
        meta, arrays = records[0]
        return cls.from_parts(meta, arrays["points"].copy(), arrays["colors"].copy())

    # --- reporting ---------------------------------------------------------------------------------
    def summary(self) -> str:
        n = self.counts()
        hinges = len(self.tree.hinge_names)
        return (
            f"{len(n)} parts, {len(self.tree.joint_names)} joints ({hinges} hinges), {int(n.sum())} surface points "
            f"(fewest {int(n.min())} in {self.part_names[int(n.argmin())]}), worst joint residual "
            f"{self.joint_residuals_mm.max(initial=0):.1f} mm, colours seen under light {self.light!r}"
        )

    def check(self) -> list[str]:
        out = [
            f"part {name!r} has only {n} surface point(s) (< {MIN_PART_POINTS}): it cannot be tracked reliably"
            for name, n in zip(self.part_names, self.counts())
            if n < MIN_PART_POINTS
        ]
        out += [
            f"joint {name!r}: fit residual {r:.1f} mm (> {RESIDUAL_WARN_MM:g} mm): its exercise's motions disagree"
            for name, r in zip(self.tree.joint_names, self.joint_residuals_mm)
            if r > RESIDUAL_WARN_MM
        ]
        return out

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        """The parts' CSPs at the reference pose (their own colours, one entity per part, and all of
        them coloured by part), the skeleton as line strips and the joint centres."""
        world = self.world_points()
        for name, x, c in zip(self.part_names, world, self.colors):
            rec.log(f"{path}/parts/{name}", rr.Points3D(x, colors=c.astype(np.uint8), radii=0.004))
        if world:
            by_part = np.concatenate(
                [np.repeat(PART_COLORS[p % len(PART_COLORS)][None], len(x), 0) for p, x in enumerate(world)]
            )
            rec.log(f"{path}/by_part", rr.Points3D(np.concatenate(world), colors=by_part, radii=0.004))
        T = self.tree.forward(self.reference_pose)
        origins = T[:, :3, 3]
        strips = [[origins[p], origins[c]] for p, c in zip(self.tree.parents, self.tree.children)]
        rec.log(f"{path}/skeleton", rr.LineStrips3D(strips, labels=list(self.tree.joint_names), radii=0.006))
        centres = origins[list(self.tree.children)]
        rec.log(f"{path}/joints", rr.Points3D(centres, labels=list(self.tree.joint_names), radii=0.015))


def light_mismatch(model_light: str, capture_light: str | None) -> str | None:
    """Why a capture lit ``capture_light`` (None: not recorded) should not be tracked with a model
    whose colours were seen under ``model_light``; None when the two agree or the capture's light
    is not known. The model's colours are fixed: under another light (or one whose shading changes
    as a limb turns while the model's does not) the colour term pulls each part towards where the
    shading matches (docs/tracking.md: a left shoulder 4.3 -> 26.8 deg, through a wrong twist)."""
    if capture_light is None or capture_light == model_light:
        return None
    if model_light == UNKNOWN_LIGHT:
        return (
            f"the capture is lit {capture_light!r}, but the model does not record the light its colours were "
            "seen under (a real acquisition, or a model.json written before it was recorded): if its "
            "acquisition was lit otherwise, the colour term will bias the pose"
        )
    return (
        f"the capture is lit {capture_light!r}, but the model's colours were seen under {model_light!r} "
        "(its acquisition's light): the colour term will pull the parts towards where the shading matches "
        f"(a twist of a limb, several degrees); light the capture as the acquisition ({model_light!r})"
    )


def write_model(model: BodyModel, folder: str | Path) -> tuple[Path, Path]:
    """``folder/model.json`` and ``folder/model.npz``; returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    json_path, npz_path = folder / MODEL_JSON, folder / MODEL_NPZ
    np.savez_compressed(npz_path, points=np.concatenate(model.points), colors=np.concatenate(model.colors))
    json_path.write_text(json.dumps(model.header(), indent=1))
    return json_path, npz_path


def read_model(path: str | Path) -> BodyModel:
    """The model in ``path``: a folder holding model.json and model.npz, or the path of either file
    (its companion beside it). Raises ModelFileError naming the file and what is wrong."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    json_path, npz_path = folder / MODEL_JSON, folder / MODEL_NPZ
    for p in (json_path, npz_path):
        if not p.is_file():
            raise ModelFileError(f"{p}: body model file not found (a model is {MODEL_JSON} + {MODEL_NPZ})")
    try:
        header = json.loads(json_path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:
        raise ModelFileError(f"{json_path}: not readable JSON ({exc})") from None
    if not isinstance(header, dict):
        raise ModelFileError(f"{json_path}: a body model header is a JSON object")
    try:
        with np.load(npz_path, allow_pickle=False) as npz:
            missing = {"points", "colors"} - set(npz.files)
            if missing:
                raise ModelFileError(f"{npz_path}: lacks the array(s) {', '.join(sorted(missing))}")
            points, colors = npz["points"], npz["colors"]
    except ModelFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:  # a cut .npz fails in any of these
        raise ModelFileError(f"{npz_path}: unreadable ({type(exc).__name__}: {exc})") from None
    try:
        return BodyModel.from_parts(header, np.asarray(points), np.asarray(colors))
    except ValueError as exc:
        raise ModelFileError(f"{json_path} + {npz_path}: {exc}") from None
