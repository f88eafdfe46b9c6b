"""pipelines/mocap.toml end to end on a tiny studio capture: model file -> poses -> exports, evaluated."""

import json
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk

from kinehull.artifacts import write_model
from kinehull.io.mocap_files import read_trc
from kinehull.pipeline import load_pipeline
from kinehull.runner import run_pipeline
from kinehull.stage import StageError
from kinehull_plugins.model.truth import true_body_model
from kinehull_plugins.studio.body import ArticulatedHuman
from kinehull_plugins.studio.bvh import parse_bvh

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "mocap.toml"
SMALL = [
    "source.motion=exercise:left_knee",
    "source.frames=10",
    "source.width=160",
    "source.height=120",
    "source.light=none",  # the true model's colours are albedo
]


@pytest.fixture(scope="module")
def mocap_run(registry, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mocap")
    h = ArticulatedHuman()
    json_path, _ = write_model(true_body_model(h, h.rest_pose(), 250), tmp / "model")
    pipeline, _ = load_pipeline(PIPELINE, registry, [*SMALL, f"model.path={json_path}", "track.initial=auto"])
    out = tmp / "run"
    result = run_pipeline(pipeline, out, registry, log=lambda s: None)
    return out, result


def test_poses_match_the_truth_and_leave_as_files(mocap_run):
    out, result = mocap_run
    m = result.output("evaluate", "metrics").scalars
    assert m["joint_position_mean_mm"] < 10 and m["hinge_angle_rmse_deg"] < 3, m
    poses = result.output("track", "poses")
    art = out / "artifacts"
    data = json.loads((art / "poses.json").read_text())
    assert data["frames"] == list(poses.frame_names) and set(data["joints"]) == set(poses.tree.joint_names)
    clip = parse_bvh(art / "poses.bvh")
    assert clip.n_frames == len(poses) and clip.fps == pytest.approx(30.0)
    names, X, rate = read_trc(art / "poses.trc")
    assert rate == 30.0 and names[:2] == ["root", "left_shoulder"]
    np.testing.assert_allclose(X[:, 1:9], poses.joint_positions, atol=1e-6)


def test_joint_angle_plot_and_curves_follow_the_truth(mocap_run):
    out, result = mocap_run
    data = (out / "artifacts" / "joint_angles.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    m = result.output("evaluate", "metrics")
    for joint in m.meta["joint_names"]:
        est, true = m.arrays[f"joint_angle/{joint}/estimate"], m.arrays[f"joint_angle/{joint}/truth"]
        assert est.shape == true.shape == (10,)
        assert np.sqrt(np.mean((est - true) ** 2)) < 3, joint
    knee = m.arrays["joint_angle/left_knee/truth"]
    assert np.ptp(knee) > 20  # the exercise bends the knee: the curves are not flat


def test_the_tracked_model_is_drawn_over_every_cameras_image(mocap_run):
    out, result = mocap_run
    summary = rerun.chunk.RrdReader(str(out / "run.rrd")).stream().collect().summary()
    for cam in result.output("source", "sequence").rig.names:
        base = f"/source/sequence/cameras/{cam}/image"
        for entity in (f"{base} ", f"{base}/tracked/parts ", f"{base}/tracked/skeleton ", f"{base}/tracked/joints "):
            assert entity in summary, entity
    assert "/views/overlay/parts " in summary and "/evaluate/metrics/joint_angle/left_knee/estimate " in summary
    assert "/track/poses/limb_error/left_hip " in summary
    assert result.output("views", "metrics").scalars["silhouette_share_min"] > 0.8


def test_missing_model_file_is_a_clear_error(registry, tmp_path):
    pipeline, _ = load_pipeline(PIPELINE, registry, [*SMALL, f"model.path={tmp_path / 'nothing' / 'model.json'}"])
    with pytest.raises(Exception, match="model.json: body model file not found") as info:
        run_pipeline(pipeline, tmp_path / "run", registry, log=lambda s: None)
    assert isinstance(info.value, StageError) or "model" in str(info.value)
