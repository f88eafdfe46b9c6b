"""A synthetic multi-camera capture: spec, on-the-fly rendering, ground truth, and writing to disk.

On disk (EasyMocap layout, see docs/studio.md)::

    intri.yml, extri.yml                  calibration as a user sees it (with calibration error)
    images/<cam>/<frame>.png              RGB
    masks/<cam>/<frame>.png               silhouettes (0 / 255)
    labels/<cam>/<frame>.png              part index per pixel, 255 on background
    background/<cam>.png                  the empty plate (``background = "plate"`` only)
    ground_truth/ground_truth.json        metadata, body, names, DOF order, units
    ground_truth/ground_truth.npz         arrays (allow_pickle=False)
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from kinehull.artifacts import GroundTruth
from kinehull.io.easymocap import write_calibration, write_view

from .body import DOF_SLICES, HINGE_NAMES, JOINT_NAMES, PART_NAMES, ArticulatedHuman, BodyParams, dof_names
from .bvh import retarget
from .motions import exercise, turntable
from .noise import NoiseParams, dropped_views, perturb_cameras, perturb_image, perturb_mask
from .plate import Plate, apply_shadow, plate, shadow_map, subject_samples
from .render import FrameRender, render_frame
from .rig import ring_rig
from .texture import Light
from .truth import StudioTruth

FORMAT_VERSION = 1
#: Ground-truth arrays indexed by frame first (a reader selecting frames slices these).
PER_FRAME_ARRAYS = ("part_poses", "joint_params", "joint_centres", "hinge_axes", "dropped")
LABEL_BACKGROUND = 255


@dataclass
class StudioSpec:
    """Everything that determines a capture.

    motion: ``turntable[:<degrees per frame>]`` (default one full turn over the frames) |
    ``exercise:<joint>`` | ``bvh:<path>``. frames: frame count (for BVH the
    most frames taken, from ``start``, at ``fps`` (None: the file's rate; ``source_fps`` overrides
    the file's rate)). light: None renders pure albedo. rig: extra ``ring_rig`` keyword arguments.
    sway: the exercises' whole-body sway (``motions.exercise``; 0: the body holds perfectly still).
    background: ``default`` (each camera's plain backdrop) | ``plate`` (a textured floor and wall,
    ``plate.py``). shadows: how much the subject's soft floor shadow darkens the plate (0: none;
    plate only), cast along the light's direction (the default light's when ``light`` is None).
    calibration_seed: seeds the calibration error (None: ``seed``): captures of one rig share it.
    """

    motion: str = "turntable"
    frames: int = 25
    width: int = 320
    height: int = 240
    n_cameras: int = 8
    body: BodyParams = field(default_factory=BodyParams)
    light: Light | None = field(default_factory=Light)
    noise: NoiseParams = field(default_factory=NoiseParams)
    seed: int = 0
    fps: float | None = None
    start: int = 0
    source_fps: float | None = None
    rig: dict = field(default_factory=dict)
    sway: float = 1.0
    background: str = "default"
    shadows: float = 0.0
    calibration_seed: int | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rig"] = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in self.rig.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> StudioSpec:
        """The spec ``to_dict`` wrote (a capture's ``ground_truth.json``, key ``spec``)."""
        d = dict(d)
        d["body"] = BodyParams(**d["body"])
        if d["light"] is not None:
            d["light"] = Light.from_dict(d["light"])
        d["noise"] = NoiseParams(**d["noise"])
        return cls(**d)


def motion_poses(spec: StudioSpec, subject: ArticulatedHuman) -> tuple[np.ndarray, float | None, dict]:
    """(F, 22) poses for the spec's motion, the frame rate when known (BVH) else ``spec.fps``, and
    JSON-able details of the motion source."""
    kind, _, arg = spec.motion.partition(":")
    if kind == "turntable":
        try:
            step = float(arg) if arg else None
        except ValueError:
            raise ValueError(f"motion {spec.motion!r}: turntable:<degrees per frame> needs a number") from None
        return (
            turntable(spec.frames, subject=subject, degrees_per_frame=step, seed=spec.seed),
            spec.fps,
            {"kind": "turntable"},
        )
    if kind == "exercise":
        poses = exercise(arg, spec.frames, spec.seed, subject=subject, sway=spec.sway)
        return poses, spec.fps, {"kind": "exercise", "joint": arg, "sway": spec.sway}
    if kind == "bvh" and arg:
        r = retarget(arg, subject, fps=spec.fps, start=spec.start, frames=spec.frames, source_fps=spec.source_fps)
        info = {
            "kind": "bvh",
            "path": arg,
            "convention": r.convention,
            "unit": list(r.unit),
            "translation_scale": r.translation_scale,
            "source_frames": r.source_frames.tolist(),
        }
        if r.fastest is not None:
            info["fastest_source_step"] = asdict(r.fastest)
        return r.poses, r.fps, info
    raise ValueError(
        f"motion {spec.motion!r}: expected 'turntable[:<deg per frame>]', 'exercise:<joint>' or 'bvh:<path>'"
    )


class StudioCapture:
    """A capture rendered on demand. ``cameras`` is the calibration a user sees (with calibration
    error applied); ``true_cameras`` the ones used for rendering."""

    def __init__(self, spec: StudioSpec):
        self.spec = spec
        self.subject = ArticulatedHuman(spec.body)
        self.poses, self.fps, self.motion_info = motion_poses(spec, self.subject)
        self.true_cameras = ring_rig(spec.n_cameras, spec.width, spec.height, **spec.rig)
        calibration_seed = spec.seed if spec.calibration_seed is None else spec.calibration_seed
        self.cameras = perturb_cameras(self.true_cameras, spec.noise, calibration_seed)
        self.frame_names = [f"{k:06d}" for k in range(len(self.poses))]
        if spec.background not in ("default", "plate"):
            raise ValueError(f"background {spec.background!r}: expected 'default' or 'plate'")
        self.dropped = dropped_views(len(self.poses), len(self.true_cameras), spec.noise, spec.seed)

    def __len__(self) -> int:
        return len(self.poses)

    def render_clean(self, k: int) -> FrameRender:
        """Frame k without image or mask noise, with depths (see :class:`FrameRender`)."""
        if self.spec.background == "default":
            return render_frame(self.subject, self.poses[k], self.true_cameras, light=self.spec.light)
        plates = self.plates()
        fr = render_frame(
            self.subject, self.poses[k], self.true_cameras, light=self.spec.light, backgrounds=[p.image for p in plates]
        )
        if self.spec.shadows <= 0:
            return fr
        T = self.subject.forward(self.poses[k])
        prims = [prim.transformed(T[p]) for p in range(len(T)) for prim in self.subject.part_primitives(p)]
        light = self.spec.light or Light()
        shadow = shadow_map(subject_samples(prims, self.spec.seed), np.asarray(light.direction))
        images = np.stack(
            [
                apply_shadow(im, m, p.floor_xy, shadow, self.spec.shadows)
                for im, m, p in zip(fr.images, fr.masks, plates)
            ]
        )
        return replace(fr, images=images)

    def plates(self) -> list[Plate]:
        """Each true camera's background plate (``background = "plate"``), as ``plate.plate`` gives it."""
        if self.spec.background != "plate":
            raise ValueError(f"background {self.spec.background!r} has no plate")
        return [plate(cam, self.spec.seed) for cam in self.true_cameras]

    def render_frame(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame k -> images (C, H, W, 3) uint8, masks (C, H, W) bool, labels (C, H, W) int8.

        Image and mask noise are applied; labels are exact. Dropped views are still rendered here:
        ``self.dropped[k]`` says which ones a dataset on disk lacks.
        """
        fr = self.render_clean(k)
        sp, seed = self.spec.noise, self.spec.seed
        images = np.stack([perturb_image(im, sp, seed, k, c) for c, im in enumerate(fr.images)])
        masks = np.stack([perturb_mask(m, sp, seed, k, c) for c, m in enumerate(fr.masks)])
        return images, masks, fr.labels

    def ground_truth(self) -> dict[str, np.ndarray]:
        """Arrays: part_poses (F, 9, 4, 4) part-to-world, joint_params (F, 22), joint_centres (F, 8, 3),
        hinge_axes (F, 4, 3) world; body: joint_offsets (8, 3), hinge_axes_local (4, 3), root_height (),
        body_height (), segment_lengths (4,) upper arm, lower arm, upper leg, lower leg (metres);
        true calibration: K (C, 3, 3), R (C, 3, 3), T (C, 3), dist (C, 5); dropped (F, C) bool."""
        s = self.subject
        cams = self.true_cameras
        return {
            "part_poses": s.forward(self.poses),
            "joint_params": self.poses.copy(),
            "joint_centres": s.joint_centres(self.poses),
            "hinge_axes": s.hinge_axes(self.poses),
            "joint_offsets": s.joint_offsets.copy(),
            "hinge_axes_local": s.hinge_axes_local.copy(),
            "root_height": np.array(s.root_height),
            "body_height": np.array(s.params.height),
            "segment_lengths": np.array(
                [s.segments.upper_arm, s.segments.lower_arm, s.segments.upper_leg, s.segments.lower_leg]
            ),
            "true_K": np.stack([c.K for c in cams]),
            "true_R": np.stack([c.R for c in cams]),
            "true_T": np.stack([c.T for c in cams]),
            "true_dist": np.stack([c.dist for c in cams]),
            "dropped": self.dropped.copy(),
        }

    def truth(self) -> StudioTruth:
        """The ground truth as typed fields (the same values as :meth:`ground_truth` and :meth:`metadata`)."""
        return StudioTruth.from_artifact(GroundTruth(self.metadata(), self.ground_truth()))

    def metadata(self) -> dict:
        """JSON-able description: spec, body, names, DOF order, conventions and units."""
        return {
            "format": "kinehull-studio",
            "format_version": FORMAT_VERSION,
            "spec": self.spec.to_dict(),
            "fps": self.fps,
            "motion": self.motion_info,
            "frames": self.frame_names,
            "per_frame_arrays": list(PER_FRAME_ARRAYS),
            "cameras": [c.name for c in self.cameras],
            "part_names": list(PART_NAMES),
            "joint_names": list(JOINT_NAMES),
            "hinge_names": list(HINGE_NAMES),
            "dof_names": dof_names(),
            "dof_slices": {k: [v.start, v.stop] for k, v in DOF_SLICES.items()},
            "body": self.subject.describe(),
            "label_background": LABEL_BACKGROUND,
            "conventions": {
                "units": "metres, radians",
                "world": "Z up, ground z = 0, rest subject faces +Y (its left is -X)",
                "camera": "x_cam = R X + T, OpenCV axes (x right, y down, z forward)",
                "part_poses": "part-local to world; part origin = proximal joint centre, rest axes = world axes",
                "joint_params": "root rotvec 0:3, root translation 3:6 (torso origin = hip-centre midpoint), "
                "then per joint in joint_names order a parent-frame rotvec (3) or hinge angle (1)",
            },
            "dropped": [[self.frame_names[f], self.cameras[c].name] for f, c in zip(*np.nonzero(self.dropped))],
        }


def write_dataset(
    capture: StudioCapture, out_dir: str | Path, progress: Callable[[int, int], None] | None = None
) -> Path:
    """Render every frame and write the EasyMocap layout plus ground truth under out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_calibration(out, capture.cameras)
    for k, frame in enumerate(capture.frame_names):
        images, masks, labels = capture.render_frame(k)
        for c, cam in enumerate(capture.cameras):
            if capture.dropped[k, c]:
                continue
            write_view(out, cam.name, frame, images[c], masks[c])
            folder = out / "labels" / cam.name
            folder.mkdir(parents=True, exist_ok=True)
            lab = np.where(labels[c] < 0, LABEL_BACKGROUND, labels[c]).astype(np.uint8)
            if not cv2.imwrite(str(folder / f"{frame}.png"), lab):
                raise OSError(f"{folder / frame}.png: could not write")
        if progress is not None:
            progress(k, len(capture))
    if capture.spec.background == "plate":
        folder = out / "background"
        folder.mkdir(exist_ok=True)
        for cam, p in zip(capture.cameras, capture.plates()):
            if not cv2.imwrite(str(folder / f"{cam.name}.png"), cv2.cvtColor(p.image, cv2.COLOR_RGB2BGR)):
                raise OSError(f"{folder / cam.name}.png: could not write")
    gt = out / "ground_truth"
    gt.mkdir(exist_ok=True)
    (gt / "ground_truth.json").write_text(json.dumps(capture.metadata(), indent=2))
    np.savez_compressed(gt / "ground_truth.npz", **capture.ground_truth())
    return out


def read_labels(root: str | Path, camera: str, frame: str) -> np.ndarray:
    """labels/<camera>/<frame>.png -> (H, W) int8 part index, -1 on background."""
    path = Path(root) / "labels" / camera / f"{frame}.png"
    lab = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if lab is None:
        raise FileNotFoundError(path)
    return np.where(lab == LABEL_BACKGROUND, -1, lab).astype(np.int8)
