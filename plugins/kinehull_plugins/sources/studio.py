"""Source stage: the synthetic studio, rendering its capture on the fly (no files needed)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import CameraRig, FrameViews, GroundTruth, MultiViewSequence
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.studio.body import BodyParams
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec
from kinehull_plugins.studio.noise import NoiseParams
from kinehull_plugins.studio.texture import StudioLight, setting_light

#: Degrees per frame above which a turntable is more than the rigid aligner follows reliably from its
#: constant-velocity start (docs/rigid_sfs.md: 60 aligned, 90 did not; this keeps a margin).
MAX_TURNTABLE_STEP_DEG = 45.0
#: a BVH joint faster than this between two source frames (m/s) is no recorded motion: a body stays
#: under ~10 (the CMU kick's foot), a leading reference pose jumps at ~80 (docs/tracker_recovery.md)
MAX_SOURCE_SPEED_M_S = 30.0


def turntable_step_deg(motion: str, frames: int) -> float | None:
    """Degrees per frame of a ``turntable[:<deg>]`` motion (None for other motions)."""
    kind, _, arg = motion.partition(":")
    if kind != "turntable":
        return None
    try:
        return abs(float(arg)) if arg else 360.0 / max(frames, 1)
    except ValueError:
        return None  # the studio reports the malformed motion itself


class StudioParams(Params):
    motion: str = Field("turntable", description="turntable[:<deg per frame>] | exercise:<joint> | bvh:<path to .bvh>")
    frames: int = Field(25, ge=1, description="frame count (BVH: at most)")
    width: int = Field(320, ge=16, le=4096)
    height: int = Field(240, ge=16, le=4096)
    cameras: int = Field(8, ge=2, le=64, description="cameras on the ring")
    seed: int = Field(0, description="drives the motion's randomness and the noise (body.seed: the subject)")
    fps: float | None = Field(None, gt=0, description="BVH: output frame rate (None: the file's)")
    start: int = Field(0, ge=0, description="BVH: first source frame")
    source_fps: float | None = Field(None, gt=0, description="BVH: override the file's frame rate")
    sway: float = Field(
        1.0, ge=0, le=5, description="exercise: the body's rigid sway (1: a few degrees and cm; 0: still)"
    )
    light: StudioLight = Field("lambert", description="Lambertian shading or pure albedo")
    background: Literal["default", "plate"] = Field(
        "default", description="default: each camera's plain backdrop; plate: a textured floor and wall"
    )
    shadows: float = Field(0.0, ge=0, le=1, description="plate: how much the subject's soft floor shadow darkens it")
    distortion: float | None = Field(None, description="radial k1 of every camera (None: no distortion)")
    body: BodyParams = Field(default_factory=BodyParams, description="subject size (height m, build, ...)")
    noise: NoiseParams = Field(default_factory=NoiseParams, description="silhouette/image/calibration faults")

    def spec(self) -> StudioSpec:
        return StudioSpec(
            motion=self.motion,
            frames=self.frames,
            width=self.width,
            height=self.height,
            n_cameras=self.cameras,
            body=self.body,
            light=setting_light(self.light),
            noise=self.noise,
            seed=self.seed,
            fps=self.fps,
            start=self.start,
            source_fps=self.source_fps,
            sway=self.sway,
            background=self.background,
            shadows=self.shadows,
            rig={} if self.distortion is None else {"distortion": self.distortion},
        )


@dataclass
class StudioFrames:
    """Renders frame k of a studio capture; the capture is rebuilt once per process (picklable)."""

    spec: StudioSpec
    _capture: StudioCapture | None = field(default=None, repr=False)

    @property
    def capture(self) -> StudioCapture:
        if self._capture is None:
            self._capture = StudioCapture(self.spec)
        return self._capture

    def __call__(self, k: int) -> FrameViews:
        images, masks, _ = self.capture.render_frame(k)
        return FrameViews(tuple(images), tuple(masks))

    def background_images(self) -> list[np.ndarray] | None:
        """Per camera the empty scene (H, W, 3) uint8 when the studio renders a plate, else None
        (what a background-difference silhouette filter reads from ``background/`` on disk)."""
        return [p.image for p in self.capture.plates()] if self.spec.background == "plate" else None

    def __getstate__(self) -> dict[str, Any]:
        return {"spec": self.spec, "_capture": None}


def studio_outputs(spec: StudioSpec) -> tuple[MultiViewSequence, GroundTruth]:
    """The capture ``spec`` describes, rendered on demand, and its ground truth."""
    loader = StudioFrames(spec)
    capture = loader.capture
    rig = CameraRig(tuple(capture.cameras))
    gt = GroundTruth(capture.metadata(), {k: np.asarray(v) for k, v in capture.ground_truth().items()})
    return MultiViewSequence(rig, capture.frame_names, loader), gt


def refuse_dropped_views(p: StudioParams) -> None:
    """A StageError for a drop rate: an in-memory sequence has every view of every frame."""
    if p.noise.drop_rate > 0:
        raise StageError(
            "noise.drop_rate only applies to captures written to disk (a sequence has every view of every "
            "frame): use `kinehull studio render ... --drop-rate R` and run with --data"
        )


class StudioSource(Stage):
    """Synthetic capture of an articulated textured human on a camera ring, with exact ground truth."""

    kind = "source"
    name = "studio"
    disk_variant = "easymocap"
    Params = StudioParams
    outputs = {
        "sequence": Port(MultiViewSequence, "rendered images and silhouettes (noise applied)"),
        "ground_truth": Port(GroundTruth, "part poses, joint parameters and centres, hinge axes, body"),
    }

    def run(self, ctx: Context) -> dict:
        p: StudioParams = self.params  # type: ignore[assignment]
        refuse_dropped_views(p)
        step = turntable_step_deg(p.motion, p.frames)
        if step is not None and p.frames > 1 and step > MAX_TURNTABLE_STEP_DEG:
            why = p.motion if ":" in p.motion else f"360 / {p.frames} frames"
            ctx.warn(
                f"turntable of {step:.0f} degrees per frame ({why}): more than the aligner follows reliably "
                f"(above {MAX_TURNTABLE_STEP_DEG:.0f}; measured: 60 aligned, 90 did not); use more frames "
                "or motion = 'turntable:<degrees per frame>'"
            )
        sequence, gt = studio_outputs(p.spec())
        jump = gt.meta["motion"].get("fastest_source_step")
        if jump is not None and jump["speed_m_s"] > MAX_SOURCE_SPEED_M_S:
            ctx.warn(
                f"BVH source frame {jump['frame']} -> {jump['frame'] + 1}: {jump['joint']} moves at "
                f"{jump['speed_m_s']:.0f} m/s, no recorded motion (a body stays under ~10); a file's first frame is "
                "often its reference (T-)pose, which no tracker follows: set start past it (e.g. start = 1)"
            )
        return {"sequence": sequence, "ground_truth": gt}
