"""The studio source on the fly and the same capture written to disk read back identically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinehull.pipeline import build_pipeline
from kinehull.runner import run_pipeline
from kinehull_plugins.sources.studio import StudioParams
from kinehull_plugins.studio.capture import StudioCapture, write_dataset

PARAMS = {"frames": 2, "width": 96, "height": 72, "cameras": 4, "noise": {"image_sigma": 2.0, "boundary_jitter_px": 1}}


def test_studio_source_matches_the_dataset_it_writes(registry, tmp_path):
    write_dataset(StudioCapture(StudioParams.model_validate(PARAMS).spec()), tmp_path / "cap")
    raw = {
        "nodes": {
            "live": {"kind": "source", "plugin": "studio", "params": PARAMS},
            "disk": {"kind": "source", "plugin": "easymocap", "params": {"path": str(tmp_path / "cap")}},
        }
    }
    result = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    live, disk = result.output("live", "sequence"), result.output("disk", "sequence")
    assert live.same_as(disk)
    gt_live, gt_disk = result.output("live", "ground_truth"), result.output("disk", "ground_truth")
    assert gt_live.arrays.keys() == gt_disk.arrays.keys()
    assert all(np.array_equal(gt_live.arrays[k], gt_disk.arrays[k]) for k in gt_live.arrays)
    assert gt_disk.meta["dof_names"] == gt_live.meta["dof_names"] and len(gt_disk.meta["dof_names"]) == 22


def test_studio_parameters_are_validated(registry):
    import pytest

    from kinehull.pipeline import PipelineError

    raw = {"nodes": {"s": {"kind": "source", "plugin": "studio", "params": {"noise": {"image_sgma": 1}}}}}
    with pytest.raises(PipelineError, match="node 's' .*parameter 'noise.image_sgma'"):
        build_pipeline(raw, registry)
    raw["nodes"]["s"]["params"] = {"light": "sun"}
    with pytest.raises(PipelineError, match="parameter 'light'"):
        build_pipeline(raw, registry)


def test_studio_command_and_stage_render_the_same_capture_for_any_seed():
    import argparse

    from kinehull_plugins.studio.cli import add_studio_commands, spec_from_args

    parser = argparse.ArgumentParser()
    add_studio_commands(parser.add_subparsers())
    args = parser.parse_args(
        [
            "studio",
            "render",
            "--motion",
            "exercise:left-shoulder",
            "--frames",
            "2",
            "--width",
            "96",
            "--height",
            "72",
            "--cameras",
            "3",
            "--seed",
            "4",
            "--out",
            "x",
        ]
    )
    from_cli = StudioCapture(spec_from_args(args))
    params = {"motion": "exercise:left_shoulder", "frames": 2, "width": 96, "height": 72, "cameras": 3, "seed": 4}
    from_stage = StudioCapture(StudioParams.model_validate(params).spec())
    for k in range(2):
        assert all(np.array_equal(a, b) for a, b in zip(from_cli.render_frame(k), from_stage.render_frame(k)))


def test_noise_values_are_checked(registry):
    import pytest

    from kinehull.pipeline import PipelineError

    for bad in ({"image_sigma": -5}, {"drop_rate": 2}):
        raw = {"nodes": {"s": {"kind": "source", "plugin": "studio", "params": {"noise": bad}}}}
        with pytest.raises(PipelineError, match="node 's'.*parameter 'noise'"):
            build_pipeline(raw, registry)


def test_a_turntable_too_fast_for_the_aligner_is_a_warning(registry, tmp_path):
    small = {"width": 48, "height": 36, "cameras": 2}
    raw = {
        "nodes": {
            "fast": {"kind": "source", "plugin": "studio", "params": {"frames": 4, **small}},  # 90 deg per frame
            "fine": {"kind": "source", "plugin": "studio", "params": {"frames": 4, "motion": "turntable:10", **small}},
            "still": {"kind": "source", "plugin": "studio", "params": {"frames": 1, **small}},  # one frame: no step
        }
    }
    result = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    warned = {name: result.nodes[name].warnings for name in raw["nodes"]}
    assert len(warned["fast"]) == 1 and "90 degrees per frame (360 / 4 frames)" in warned["fast"][0]
    assert warned["fine"] == [] and warned["still"] == []


def test_studio_render_like_a_pipeline_takes_its_source_settings():
    """`studio render --like rigid_sfs` renders what rigid_sfs's own source renders (its light), and
    flags given on the command line win over the pipeline's values."""
    import argparse

    from kinehull.pipeline import pipeline_path, read_pipeline_file
    from kinehull_plugins.studio.cli import add_studio_commands, spec_from_args

    parser = argparse.ArgumentParser()
    add_studio_commands(parser.add_subparsers())
    spec = spec_from_args(parser.parse_args(["studio", "render", "--like", "rigid_sfs", "--frames", "3", "--out", "x"]))
    source = read_pipeline_file(pipeline_path("rigid_sfs"))["nodes"]["source"]["params"]
    want = StudioParams.model_validate({**source, "frames": 3}).spec()
    assert spec == want and spec.light is None and spec.frames == 3
    plain = spec_from_args(parser.parse_args(["studio", "render", "--motion", "turntable", "--out", "x"]))
    assert plain.light is not None  # without --like: the studio's own default, Lambertian


def test_a_bvh_starting_on_its_reference_pose_is_a_warning(registry, tmp_path):
    """cmu_01_01's source frame 0 is the T-pose; the recording starts at frame 1."""
    import pytest

    from kinehull_plugins.studio.bvh import parse_bvh, retarget

    mocap = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"
    if not (mocap / "cmu_01_01.bvh").is_file():
        pytest.skip("../shared/data/mocap not present")
    clip = parse_bvh(mocap / "cmu_01_01.bvh")
    from_zero, from_one = (retarget(clip, fps=30, start=s, frames=3).fastest for s in (0, 1))
    assert from_zero is not None and from_zero.frame == 0 and from_zero.speed_m_s > 60
    assert from_one is not None and from_one.speed_m_s < 5
    small = {"width": 48, "height": 36, "cameras": 2, "frames": 2, "motion": f"bvh:{mocap / 'cmu_01_01.bvh'}"}
    raw = {
        "nodes": {
            "tpose": {"kind": "source", "plugin": "studio", "params": small},
            "recorded": {"kind": "source", "plugin": "studio", "params": {**small, "start": 1}},
        }
    }
    result = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    (line,) = result.nodes["tpose"].warnings
    assert "BVH source frame 0 -> 1" in line and "start = 1" in line
    assert result.nodes["recorded"].warnings == []
