"""Acquisitions: rendering one to a folder, reading it back (studio in memory and from disk), and
missing joint folders."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from stage_context import stage_context

from kinehull.artifacts import Acquisition, artifact_type, read_model
from kinehull.cli import main
from kinehull.pipeline import replace_source
from kinehull.recording.mcap_store import read_run
from kinehull.registry import Registry
from kinehull.stage import StageError
from kinehull_plugins.sources.acquisition import (
    AcquisitionFolder,
    AcquisitionFolderParams,
    StudioAcquisition,
    StudioAcquisitionParams,
)
from kinehull_plugins.studio.body import JOINT_NAMES, ArticulatedHuman

TINY = ["--frames", "4", "--cameras", "4", "--width", "96", "--height", "72"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("acq") / "acq"
    assert main(["studio", "render", "--acquisition", str(root), *TINY]) == 0
    return root


def test_render_writes_a_capture_per_joint_that_reads_back_as_the_studio_one(folder: Path, tmp_path: Path) -> None:
    assert sorted(p.name for p in folder.iterdir()) == sorted(["reference", *JOINT_NAMES])
    ctx = stage_context(tmp_path, "source")
    on_disk = AcquisitionFolder(AcquisitionFolderParams(path=folder)).run(ctx)["acquisition"]
    params = StudioAcquisitionParams(frames=4, cameras=4, width=96, height=72)
    studio = StudioAcquisition(params).run(stage_context(tmp_path, "source"))["acquisition"]
    assert on_disk.names == studio.names == ("reference", *JOINT_NAMES)
    for a, b in zip(on_disk.captures, studio.captures):
        fa, fb = a.sequence.frame(1), b.sequence.frame(1)
        assert all(np.array_equal(x, y) for x, y in zip(fa.images + fa.masks, fb.images + fb.masks)), a.name
        assert a.ground_truth is not None and b.ground_truth is not None
        np.testing.assert_array_equal(a.ground_truth.arrays["joint_params"], b.ground_truth.arrays["joint_params"])
    motions = [c.ground_truth.meta["motion"] for c in studio.captures]  # type: ignore[union-attr]
    assert motions[0]["kind"] == "turntable" and [m["joint"] for m in motions[1:]] == list(JOINT_NAMES)
    # One rig: every capture carries the same calibration (error included); seeds differ.
    K = [c.sequence.rig.cameras[0].K for c in studio.captures]
    assert all(np.array_equal(K[0], k) for k in K)
    seeds = {c.ground_truth.meta["spec"]["seed"] for c in studio.captures}  # type: ignore[union-attr]
    assert len(seeds) == 9
    back = artifact_type("Acquisition").from_records(list(studio.to_records()))
    assert isinstance(back, Acquisition) and back.names == studio.names
    assert back.captures[3].sequence.same_as(studio.captures[3].sequence)
    assert back.captures[3].ground_truth.same_as(studio.captures[3].ground_truth)  # type: ignore[union-attr]


def test_missing_joint_folders_are_named_or_skipped(folder: Path, tmp_path: Path) -> None:
    root = tmp_path / "acq"
    shutil.copytree(folder, root)
    shutil.rmtree(root / "left_knee")
    shutil.rmtree(root / "right_elbow")
    with pytest.raises(StageError, match="lacks the exercise capture.s. right_elbow, left_knee"):
        AcquisitionFolder(AcquisitionFolderParams(path=root)).run(stage_context(tmp_path, "source"))
    ctx = stage_context(tmp_path, "source")
    acq = AcquisitionFolder(AcquisitionFolderParams(path=root, skip_missing=True)).run(ctx)["acquisition"]
    assert "right_elbow" not in acq.names and len(acq.names) == 7
    assert any("right_elbow, left_knee" in w for w in ctx.warnings)
    shutil.rmtree(root / "reference")
    with pytest.raises(StageError, match="no reference capture"):
        AcquisitionFolder(AcquisitionFolderParams(path=root, skip_missing=True)).run(stage_context(tmp_path, "source"))


def test_render_refuses_to_overwrite_and_unknown_joints(folder: Path, tmp_path: Path) -> None:
    assert main(["studio", "render", "--acquisition", str(folder), *TINY]) == 2
    assert main(["studio", "render", "--acquisition", str(tmp_path / "x"), "--joints", "left_wrist", *TINY]) == 2


def test_data_picks_the_reader_of_the_source(registry: Registry) -> None:
    raw = {"nodes": {"src": {"kind": "source", "plugin": "studio-acquisition", "params": {"frames": 3}}}}
    replace_source(raw, Path("/data/acq"), registry)
    assert raw["nodes"]["src"] == {"kind": "source", "plugin": "acquisition", "params": {"path": "/data/acq"}}
    raw = {"nodes": {"src": {"kind": "source", "plugin": "studio"}}}
    replace_source(raw, Path("/data/cap"), registry)
    assert raw["nodes"]["src"]["plugin"] == "easymocap"


def test_body_model_pipeline_on_an_acquisition_folder(folder: Path, tmp_path: Path) -> None:
    """End to end with --data, EM replaced by the studio's truth (EM is measured in docs/body_model.md):
    the plumbing, the files, and joints that are roughly right even at 96x72 with 4 cameras."""
    out = tmp_path / "run"
    settings = ["model.segmentation.plugin=studio-truth", "model.joints.plugin=robust-svd"]
    argv = ["run", "body_model", "--data", str(folder), "--out", str(out)]
    assert main([*argv, *(x for s in settings for x in ("--set", s))]) == 0
    model = read_model(out / "artifacts")
    assert model.part_names[0] == "torso" and len(model.tree.joint_names) == 8
    assert model.tree.hinge_names == ("left_elbow", "right_elbow", "left_knee", "right_knee")
    run = read_run(out / "run.mcap")
    scalars = run.output("evaluate", "metrics").meta["scalars"]  # type: ignore[attr-defined]
    # each exercise's record carries its segmentation stage's convergence (the truth: no iterations)
    timing = run.iterations("model", "timing")
    assert [m.meta["exercise"] for m in timing] == list(JOINT_NAMES)  # type: ignore[attr-defined]
    assert all(m.scalars["em_iterations"] == 0 and m.scalars["seconds"] > 0 for m in timing)  # type: ignore[attr-defined]
    for joint in ("left_shoulder", "right_shoulder", "left_hip", "right_hip"):
        assert scalars[f"{joint}_centre_mm"] < 25, (joint, scalars)
    assert scalars["axis_max_deg"] < 3 and scalars["parts_right_pct"] > 50
    # each hinge's angle grows the way the body bends (its reference pose is the studio's rest, whose
    # part frames are the world's): a reversed axis doubled the tracker's hinge errors
    true_axes = ArticulatedHuman().tree.hinge_axes
    for j in np.flatnonzero(model.tree.is_hinge):
        assert model.tree.hinge_axes[j] @ true_axes[j] > 0.99, model.tree.joint_names[j]
