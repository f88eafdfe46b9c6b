"""The studio's ground truth as typed fields, read from a ``GroundTruth`` artifact or a capture folder.

The artifact (and the ``ground_truth/`` folder a capture writes) stays a free bundle of named arrays
plus JSON metadata, so old recordings stay readable. Code that needs the truth builds a
:class:`StudioTruth` from it once: a missing or misshapen entry is then one clear error, not a
``KeyError`` deep inside an evaluator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinehull.artifacts import GroundTruth
from kinehull.geometry.camera import Camera
from kinehull.geometry.kinematics import KinematicTree
from kinehull.geometry.rigid import invert
from kinehull_plugins.sources.easymocap import read_ground_truth

from .body import JOINT_CHILD, JOINT_PARENT, ArticulatedHuman, BodyParams
from .texture import Light, light_name

FORMAT = "kinehull-studio"
#: Array name -> shape, with F frames, C cameras; the rest fixed by the studio's 9-part, 22-DOF body.
ARRAY_SHAPES: dict[str, tuple[str | int, ...]] = {
    "part_poses": ("F", 9, 4, 4),
    "joint_params": ("F", 22),
    "joint_centres": ("F", 8, 3),
    "hinge_axes": ("F", 4, 3),
    "dropped": ("F", "C"),
    "joint_offsets": (8, 3),
    "hinge_axes_local": (4, 3),
    "root_height": (),
    "body_height": (),
    "segment_lengths": (4,),
    "true_K": ("C", 3, 3),
    "true_R": ("C", 3, 3),
    "true_T": ("C", 3),
    "true_dist": ("C", 5),
}
META_KEYS = ("frames", "cameras", "part_names", "joint_names", "hinge_names", "dof_names", "spec", "body", "motion")


def recorded_light(gt: GroundTruth | None) -> str | None:
    """The light a capture was rendered under (``texture.light_name``), from its ground truth's
    ``spec``; None when that is not recorded (no ground truth: a real capture, or not a studio one)."""
    spec = None if gt is None else gt.meta.get("spec")
    if not isinstance(spec, dict) or "light" not in spec:
        return None
    light = spec["light"]
    try:
        return light_name(None if light is None else Light.from_dict(light))
    except (TypeError, KeyError):
        return None  # a spec of another shape says nothing certain about the light


class TruthError(ValueError):
    """The ground truth is not a (complete) studio ground truth."""


@dataclass(frozen=True, eq=False)
class StudioTruth:
    """The exact answer for a studio capture of F frames and C cameras (metres, radians).

    Per frame: ``part_poses`` (F, 9, 4, 4) part-to-world, ``joint_params`` (F, 22) pose vectors,
    ``joint_centres`` (F, 8, 3) and ``hinge_axes`` (F, 4, 3) in the world, ``dropped`` (F, C) bool
    (views a capture on disk lacks). Body: ``joint_offsets`` (8, 3) and ``hinge_axes_local`` (4, 3)
    in the parent's frame, the segment lengths, ``root_height`` (rest root z), ``body_height``, the
    ``body`` parameters and ``tree`` (the true :class:`KinematicTree`). ``true_cameras``: the
    calibration used for rendering (a capture's own calibration may carry calibration error).
    Motion: ``motion_kind`` (``turntable``, ``exercise``, ``bvh``), ``exercise_joint`` (the joint an
    exercise moves, else None), ``fps`` (None when unknown) and ``motion`` (the full JSON details).
    ``spec``: the capture's ``StudioSpec`` as JSON (``StudioSpec.from_dict`` makes it again).
    """

    frame_names: tuple[str, ...]
    camera_names: tuple[str, ...]
    part_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    hinge_names: tuple[str, ...]
    dof_names: tuple[str, ...]
    part_poses: np.ndarray
    joint_params: np.ndarray
    joint_centres: np.ndarray
    hinge_axes: np.ndarray
    dropped: np.ndarray
    joint_offsets: np.ndarray
    hinge_axes_local: np.ndarray
    upper_arm: float
    lower_arm: float
    upper_leg: float
    lower_leg: float
    root_height: float
    body_height: float
    body: BodyParams
    true_cameras: tuple[Camera, ...]
    motion_kind: str
    exercise_joint: str | None
    fps: float | None
    tree: KinematicTree
    motion: dict[str, Any] = field(default_factory=dict)
    spec: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame_names)

    # --- construction --------------------------------------------------------------------------------
    @classmethod
    def from_artifact(cls, gt: GroundTruth) -> StudioTruth:
        """The typed truth of a studio ``GroundTruth``; raises :class:`TruthError` naming what is
        missing or misshapen when it is not one."""
        meta, arrays = gt.meta, gt.arrays
        if meta.get("format") != FORMAT:
            raise TruthError(f"not a studio ground truth: format is {meta.get('format')!r}, expected {FORMAT!r}")
        lacking = [f"meta {k!r}" for k in META_KEYS if k not in meta] + [
            f"array {k!r}" for k in ARRAY_SHAPES if k not in arrays
        ]
        if lacking:
            raise TruthError(f"studio ground truth lacks {', '.join(lacking)}")
        sizes = {"F": len(meta["frames"]), "C": len(meta["cameras"])}
        for name, want in ARRAY_SHAPES.items():
            shape = tuple(sizes[d] if isinstance(d, str) else d for d in want)
            if arrays[name].shape != shape:
                raise TruthError(f"studio ground truth: {name} has shape {arrays[name].shape}, expected {shape}")
        try:
            body = BodyParams(**meta["body"]["params"])
            width, height = int(meta["spec"]["width"]), int(meta["spec"]["height"])
            motion = dict(meta["motion"])
            kind = str(motion["kind"])
        except (KeyError, TypeError, ValueError) as exc:
            raise TruthError(f"studio ground truth: malformed metadata ({type(exc).__name__}: {exc})") from None
        joints, hinges = tuple(meta["joint_names"]), tuple(meta["hinge_names"])
        axes = np.full((len(joints), 3), np.nan)
        for name, axis in zip(hinges, arrays["hinge_axes_local"]):
            axes[joints.index(name)] = axis
        tree = KinematicTree(
            tuple(meta["part_names"]), joints, JOINT_PARENT, JOINT_CHILD, arrays["joint_offsets"], axes
        )
        K, R, T, dist = (arrays[k] for k in ("true_K", "true_R", "true_T", "true_dist"))
        cameras = tuple(
            Camera(name, width, height, K[c], R[c], T[c], dist[c]) for c, name in enumerate(meta["cameras"])
        )
        upper_arm, lower_arm, upper_leg, lower_leg = (float(v) for v in arrays["segment_lengths"])
        fps = meta.get("fps")
        return cls(
            frame_names=tuple(meta["frames"]),
            camera_names=tuple(meta["cameras"]),
            part_names=tree.part_names,
            joint_names=joints,
            hinge_names=hinges,
            dof_names=tuple(meta["dof_names"]),
            part_poses=arrays["part_poses"].astype(np.float64),
            joint_params=arrays["joint_params"].astype(np.float64),
            joint_centres=arrays["joint_centres"].astype(np.float64),
            hinge_axes=arrays["hinge_axes"].astype(np.float64),
            dropped=arrays["dropped"].astype(bool),
            joint_offsets=tree.offsets,
            hinge_axes_local=arrays["hinge_axes_local"].astype(np.float64),
            upper_arm=upper_arm,
            lower_arm=lower_arm,
            upper_leg=upper_leg,
            lower_leg=lower_leg,
            root_height=float(arrays["root_height"]),
            body_height=float(arrays["body_height"]),
            body=body,
            true_cameras=cameras,
            motion_kind=kind,
            exercise_joint=str(motion["joint"]).replace("-", "_") if kind == "exercise" else None,
            fps=None if fps is None else float(fps),
            tree=tree,
            motion=motion,
            spec=json.loads(json.dumps(meta["spec"])),  # as a capture on disk has it: lists, not tuples
        )

    @classmethod
    def read(cls, capture_dir: str | Path) -> StudioTruth:
        """The truth in ``capture_dir/ground_truth/`` (as ``write_dataset`` writes it; no pickle)."""
        gt = read_ground_truth(Path(capture_dir))
        if gt is None:
            raise TruthError(f"{capture_dir}: no ground_truth/ground_truth.json and .npz")
        return cls.from_artifact(gt)

    # --- derived -----------------------------------------------------------------------------------
    def relative_motions(self, part: int | str, reference: int = 0) -> np.ndarray:
        """(F, 4, 4) the part's motion ``X_t = M_t X_ref`` from frame ``reference``."""
        q = self.part_names.index(part) if isinstance(part, str) else part
        poses = self.part_poses[:, q]
        return poses @ invert(poses[reference])

    def subject(self) -> ArticulatedHuman:
        """The studio subject the capture was rendered from."""
        return ArticulatedHuman(self.body)

    def moving_parts(self) -> tuple[int, ...]:
        """Indices of the parts an exercise moves against the rest: its joint's child and every part
        below it. Raises :class:`TruthError` for a motion that is not an exercise."""
        if self.exercise_joint is None:
            raise TruthError(f"a {self.motion_kind} motion has no single moving joint")
        return self.tree.subtree(self.exercise_joint)
