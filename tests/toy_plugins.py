"""Stage variants defined outside the package, for framework tests: a third-party plugin's view."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field

from kinehull.artifacts import CameraRig, FrameViews, GroundTruth, Metrics, MultiViewSequence, VoxelHull
from kinehull.geometry.camera import Camera, look_at
from kinehull.hookspec import hookimpl
from kinehull.stage import Context, Params, Port, Slot, Stage


def sphere_rig(n: int = 4, width: int = 80, height: int = 60) -> CameraRig:
    K = np.array([[70.0, 0, width / 2], [0, 70.0, height / 2], [0, 0, 1]])
    cams = []
    for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False)):
        R, T = look_at([3 * np.cos(a), 3 * np.sin(a), 1.0], [0, 0, 1.0])
        cams.append(Camera(f"{i:02d}", width, height, K, R, T))
    return CameraRig(tuple(cams))


@dataclass(frozen=True)
class SphereFrames:
    """Frame k: a sphere of radius 0.4 at (0.05 k, 0, 1), shaded by its normal."""

    rig: CameraRig

    def __call__(self, k: int) -> FrameViews:
        centre, radius = np.array([0.05 * k, 0.0, 1.0]), 0.4
        images, masks = [], []
        for cam in self.rig.cameras:
            v, u = np.mgrid[0 : cam.height, 0 : cam.width]
            d = cam.pixel_rays(np.stack([u.ravel(), v.ravel()], axis=1))
            o = cam.center - centre
            b = d @ o
            disc = b * b - (o @ o - radius**2)
            hit = disc > 0
            lam = -b - np.sqrt(np.maximum(disc, 0))
            normal = (cam.center + lam[:, None] * d - centre) / radius
            img = np.where(hit[:, None], (normal * 0.5 + 0.5) * 255, 20).astype(np.uint8)
            images.append(img.reshape(cam.height, cam.width, 3))
            masks.append(hit.reshape(cam.height, cam.width))
        return FrameViews(tuple(images), tuple(masks))


class ToySourceParams(Params):
    frames: int = Field(3, ge=1)
    cameras: int = Field(4, ge=2)


class ToySource(Stage):
    """A sphere moving along x, seen by a ring of cameras."""

    kind = "source"
    name = "toy-spheres"
    Params = ToySourceParams
    outputs = {"sequence": Port(MultiViewSequence)}

    def run(self, ctx: Context) -> dict:
        rig = sphere_rig(self.params.cameras)
        return {"sequence": MultiViewSequence(rig, [f"{k:06d}" for k in range(self.params.frames)], SphereFrames(rig))}


class FailParams(Params):
    message: str = "boom"


class Fail(Stage):
    """Always raises."""

    kind = "evaluator"
    name = "toy-fail"
    Params = FailParams
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        raise ValueError(self.params.message)


class VolumeParams(Params):
    scale: float = 1.0


class Volume(Stage):
    """Records the hull volume as a metric."""

    kind = "evaluator"
    name = "toy-volume"
    Params = VolumeParams
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        return {"metrics": Metrics({"scalars": {"volume_l": hull.volume * 1000 * self.params.scale}})}


class RepeatParams(Params):
    step: Slot = Slot(plugin="toy-volume")
    iterations: int = 3
    repeats: int = 1  # the whole loop again, once per item (as the body model runs the EM per exercise)


class Repeat(Stage):
    """Composite: runs its evaluator slot several times (``ctx.run_stage``), recording each iteration."""

    kind = "segmentation"
    name = "toy-repeat"
    Params = RepeatParams
    slots = {"step": "evaluator"}
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        sub = ctx.make_stage("evaluator", self.params.step)
        out: dict = {}
        for r in range(self.params.repeats):
            with ctx.scope(f"item {r}"):
                for i in range(self.params.iterations):
                    out = ctx.run_stage(sub, hull=hull)
                    ctx.record_iteration(i, out)
        return out


@hookimpl
def kinehull_register_stages(register):  # type: ignore[no-untyped-def]
    for stage in (ToySource, Fail, Volume, Repeat):
        register(stage)


class HullFromMetrics(Stage):
    """Only exists so a test can build a cycle of matching port types."""

    kind = "hull"
    name = "toy-hull-from-metrics"
    inputs = {"metrics": Port(Metrics)}
    outputs = {"hull": Port(VoxelHull)}


@hookimpl(specname="kinehull_register_stages")
def register_cycle_helper(register):  # type: ignore[no-untyped-def]
    register(HullFromMetrics)


class NeedsTruth(Stage):
    """Requires ground truth (to test an optional output feeding a required input)."""

    kind = "evaluator"
    name = "toy-needs-truth"
    inputs = {"truth": Port(GroundTruth)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, truth: GroundTruth) -> dict:
        return {"metrics": Metrics({"scalars": {"n": float(len(truth.arrays))}})}


class BadMetrics(Stage):
    """Returns metadata that cannot be recorded (an object in the JSON part)."""

    kind = "evaluator"
    name = "toy-bad-metrics"
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        return {"metrics": Metrics({"scalars": {"v": 1.0}, "tags": {"a", "b"}})}


class Undrawable(Metrics):
    """Records fine, but cannot be drawn in rerun."""

    type_name = "ToyUndrawable"

    def log_rerun(self, rec, path):  # type: ignore[no-untyped-def]
        raise ValueError("this artifact cannot be drawn")


class UndrawableMetrics(Stage):
    """Outputs an artifact whose log_rerun fails (in the rerun writer process)."""

    kind = "evaluator"
    name = "toy-undrawable"
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Undrawable)}

    def run(self, ctx: Context, hull: VoxelHull) -> dict:
        return {"metrics": Undrawable({"scalars": {"v": 1.0}})}


class MisbehaveParams(Params):
    how: Literal["list", "port", "type", "none"] = "none"


class Misbehave(Stage):
    """Breaks the output contract as ``how`` says (a sub-stage for composite-stage tests)."""

    kind = "evaluator"
    name = "toy-misbehave"
    Params = MisbehaveParams
    inputs = {"hull": Port(VoxelHull)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, hull: VoxelHull) -> object:
        return {
            "list": [Metrics({})],
            "port": {"metric": Metrics({})},
            "type": {"metrics": hull},
            "none": {"metrics": None},
        }[self.params.how]


@hookimpl(specname="kinehull_register_stages")
def register_error_helpers(register):  # type: ignore[no-untyped-def]
    register(NeedsTruth)
    register(BadMetrics)
    register(UndrawableMetrics)
    register(Misbehave)


# Plugins as objects, for registry tests: passed to load_registry, or named by fake entry points
# ("toy_plugins:KindPlugin").


class Smooth(Stage):
    """A variant of a kind that only its plugin declares."""

    kind = "toy-smoother"
    name = "toy-smooth"
    inputs = {"metrics": Port(Metrics)}
    outputs = {"metrics": Port(Metrics)}

    def run(self, ctx: Context, metrics: Metrics) -> dict:
        return {"metrics": metrics}


class KindPlugin:
    """Declares the stage kind ``toy-smoother`` and a variant of it."""

    @staticmethod
    @hookimpl
    def kinehull_register_kinds(register):  # type: ignore[no-untyped-def]
        register("toy-smoother", "smooths metrics (a kind of a third-party plugin)")

    @staticmethod
    @hookimpl
    def kinehull_register_stages(register):  # type: ignore[no-untyped-def]
        register(Smooth)


class SameKindPlugin:
    """Declares ``toy-smoother`` again, as ``KindPlugin`` does: allowed."""

    kinehull_register_kinds = KindPlugin.kinehull_register_kinds


class ConflictingKindPlugin:
    """Declares ``toy-smoother`` with another description."""

    @staticmethod
    @hookimpl
    def kinehull_register_kinds(register):  # type: ignore[no-untyped-def]
        register("toy-smoother", "something else entirely")


class BadKindPlugin:
    """Declares ``toy-smoother``, then a kind with an invalid name, and provides ``Smooth``."""

    @staticmethod
    @hookimpl
    def kinehull_register_kinds(register):  # type: ignore[no-untyped-def]
        register("toy-smoother", "smooths metrics (a kind of a third-party plugin)")
        register("bad/kind", "a kind's name cannot hold '/'")

    kinehull_register_stages = KindPlugin.kinehull_register_stages


class Orphan(Volume):
    """Registered by a plugin whose hook then fails: must not stay registered."""

    name = "toy-orphan"


class RaisingPlugin:
    """Registers a variant, then its hook raises."""

    @staticmethod
    @hookimpl
    def kinehull_register_stages(register):  # type: ignore[no-untyped-def]
        register(Orphan)
        raise RuntimeError("the plugin's own bug")


class NoKind(Volume):
    """Of a kind nobody declares."""

    kind = "no-such-kind"
    name = "toy-no-kind"


class InvalidPlugin:
    """Registers a variant of an undeclared kind (a RegistryError)."""

    @staticmethod
    @hookimpl
    def kinehull_register_stages(register):  # type: ignore[no-untyped-def]
        register(NoKind)


class UnknownHookPlugin:
    """Implements a hook this kinehull does not have."""

    @staticmethod
    @hookimpl
    def kinehull_register_frobnicators(register):  # type: ignore[no-untyped-def]
        pass


class BadCommandsPlugin:
    """Its ``kinehull_add_commands`` raises."""

    @staticmethod
    @hookimpl
    def kinehull_add_commands(subparsers):  # type: ignore[no-untyped-def]
        raise ValueError("no commands today")


def em_pipeline(step: dict, iterations: int = 3) -> dict:
    """A raw pipeline: toy spheres, a hull, and the toy composite iterating ``step`` over it."""
    return {
        "nodes": {
            "src": {"kind": "source", "plugin": "toy-spheres", "params": {"frames": 1}},
            "hull": {
                "kind": "hull",
                "plugin": "voxel-carving",
                "inputs": {"sequence": "src.sequence"},
                "params": {"resolution": 8},
            },
            "em": {
                "kind": "segmentation",
                "plugin": "toy-repeat",
                "inputs": {"hull": "hull.hull"},
                "params": {"iterations": iterations, "step": step},
            },
        }
    }
