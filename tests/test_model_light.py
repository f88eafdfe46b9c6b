"""The light a body model's colours were seen under: recorded in model.json, read back from older
files as unknown, and checked against the light of the capture a mocap run tracks (docs/tracking.md:
an albedo model on a Lambert-lit clip put the demo's left shoulder 26.8 deg off, against 4.3)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

from kinehull.artifacts import Acquisition, BodyModel, Capture, GroundTruth, read_model, write_model
from kinehull.artifacts.body_model import UNKNOWN_LIGHT
from kinehull.pipeline import load_pipeline
from kinehull.registry import Registry
from kinehull.stage import Context
from kinehull_plugins.model.from_file import FromFileParams, ModelFromFile
from kinehull_plugins.model.plugin import FromExercises, FromExercisesParams
from kinehull_plugins.model.truth import true_body_model
from kinehull_plugins.sources.easymocap import read_ground_truth
from kinehull_plugins.sources.studio import StudioParams, studio_outputs
from kinehull_plugins.studio.acquisition import REFERENCE
from kinehull_plugins.studio.body import JOINT_NAMES, ArticulatedHuman
from kinehull_plugins.studio.capture import StudioCapture, write_dataset
from kinehull_plugins.studio.texture import Light, StudioLight, light_name, setting_light
from kinehull_plugins.studio.truth import recorded_light

MOCAP = Path(__file__).resolve().parents[1] / "pipelines" / "mocap.toml"


@pytest.fixture(scope="module")
def model() -> BodyModel:
    h = ArticulatedHuman()
    return true_body_model(h, h.rest_pose(), points_per_part=30)


def clip_truth(light: str) -> GroundTruth:
    """The ground truth of a small studio clip lit ``light`` (nothing is rendered)."""
    params = StudioParams(motion="exercise:left_shoulder", frames=2, width=32, height=24, light=light)  # type: ignore[arg-type]
    return studio_outputs(params.spec())[1]


def load(path: Path, ground_truth: GroundTruth | None, tmp_path: Path) -> list[str]:
    """The warnings of model/from-file reading ``path`` for a capture with ``ground_truth``."""
    ctx = Context("model", tmp_path, None, lambda *a: None, None, None, wiring={"ground_truth": "clip.ground_truth"})  # type: ignore[arg-type]
    ModelFromFile(FromFileParams(path=str(path))).run(ctx, ground_truth=ground_truth)
    return ctx.warnings


def test_the_light_goes_into_model_json_and_comes_back(model: BodyModel, tmp_path: Path) -> None:
    json_path, _ = write_model(dataclasses.replace(model, light="lambert"), tmp_path)
    assert json.loads(json_path.read_text())["light"] == "lambert"
    assert read_model(json_path).light == "lambert"
    assert model.light == "none"  # the true surface's colours are albedo
    with pytest.raises(ValueError, match="light must be a non-empty name"):
        dataclasses.replace(model, light="")


def test_an_older_model_json_without_the_light_still_loads(model: BodyModel, tmp_path: Path) -> None:
    json_path, _ = write_model(model, tmp_path)
    header = json.loads(json_path.read_text())
    del header["light"], header["n_cameras"]  # as files of the earlier rounds were written
    json_path.write_text(json.dumps(header))
    old = read_model(json_path)
    assert old.light == UNKNOWN_LIGHT and old.n_cameras == 0
    np.testing.assert_array_equal(np.concatenate(old.points), np.concatenate(model.points))


def test_a_capture_on_disk_records_its_light(tmp_path: Path) -> None:
    spec = StudioParams(motion="exercise:left_knee", frames=1, width=32, height=24, light="none").spec()
    write_dataset(StudioCapture(spec), tmp_path / "clip")
    assert recorded_light(read_ground_truth(tmp_path / "clip")) == "none"
    spec = dataclasses.replace(spec, light=Light(ambient=0.5))  # JSON gives its direction back as a list
    write_dataset(StudioCapture(spec), tmp_path / "dim")
    assert recorded_light(read_ground_truth(tmp_path / "dim")) == light_name(Light(ambient=0.5))


def test_a_studio_capture_records_its_light() -> None:
    assert recorded_light(clip_truth("none")) == "none" and recorded_light(clip_truth("lambert")) == "lambert"
    assert recorded_light(None) is None  # a real capture: no ground truth
    assert recorded_light(GroundTruth({"format": "other"}, {})) is None
    assert light_name(Light()) == "lambert" and light_name(None) == "none"
    assert [light_name(setting_light(s)) for s in get_args(StudioLight)] == list(get_args(StudioLight))
    with pytest.raises(ValueError, match="lambert, none"):
        setting_light("dim")  # type: ignore[arg-type]
    dim = light_name(Light(ambient=0.2))
    assert dim.startswith("lambert(") and dim != light_name(Light())  # another light is not 'lambert'


def test_a_clip_lit_otherwise_than_the_model_is_warned_naming_both(model: BodyModel, tmp_path: Path) -> None:
    json_path, _ = write_model(model, tmp_path)  # light 'none'
    warned = load(json_path, clip_truth("lambert"), tmp_path)
    assert len(warned) == 1
    assert "lit 'lambert'" in warned[0] and "seen under 'none'" in warned[0]
    assert "--set clip.light=none" in warned[0]  # the source node the ground truth came from
    assert load(json_path, clip_truth("none"), tmp_path) == []  # lit alike
    assert load(json_path, None, tmp_path) == []  # a real capture's light is not known: nothing to compare


def test_a_model_of_unrecorded_light_says_so_on_a_studio_clip(model: BodyModel, tmp_path: Path) -> None:
    json_path, _ = write_model(dataclasses.replace(model, light=UNKNOWN_LIGHT), tmp_path)
    warned = load(json_path, clip_truth("lambert"), tmp_path)
    assert len(warned) == 1 and "does not record the light" in warned[0]
    assert load(json_path, None, tmp_path) == []


def test_mocap_checks_the_clips_light_against_the_model(registry: Registry) -> None:
    pipeline, _ = load_pipeline(MOCAP, registry)
    assert pipeline.nodes["model"].inputs == {"ground_truth": ("source", "ground_truth")}
    assert pipeline.order.index("model") < pipeline.order.index("track")
    on_disk, _ = load_pipeline(MOCAP, registry, data_dir=Path("CLIP"))
    assert on_disk.nodes["model"].inputs == {"ground_truth": ("source", "ground_truth")}


def test_the_builder_warns_of_exercises_lit_otherwise_than_the_reference(tmp_path: Path) -> None:
    def capture(name: str, light: str) -> Capture:
        motion = "turntable" if name == REFERENCE else f"exercise:{name}"
        params = StudioParams(motion=motion, frames=1, width=32, height=24, light=light)  # type: ignore[arg-type]
        return Capture(name, *studio_outputs(params.spec()))

    class Stop(Exception):
        pass

    def no_stage(kind: str, slot: object) -> None:
        raise Stop  # the light is checked before any sub-stage runs

    names = (REFERENCE, *JOINT_NAMES)
    for lights, warned in (({}, False), ({"left_knee": "lambert"}, True)):
        acquisition = Acquisition(tuple(capture(n, lights.get(n, "none")) for n in names))
        ctx = Context("model", tmp_path, None, lambda *a: None, None, no_stage)  # type: ignore[arg-type]
        with pytest.raises(Stop):
            FromExercises(FromExercisesParams()).run(ctx, acquisition)
        assert bool(ctx.warnings) == warned, ctx.warnings
        if warned:
            assert "lit 'none', but not left_knee ('lambert')" in ctx.warnings[0]
