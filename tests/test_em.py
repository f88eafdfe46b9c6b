"""The EM composite (``segmentation/em``), the joint pipeline end to end on a studio capture written
to disk, the articulated evaluator, the joints.json exporter, and the bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kinehull.artifacts import Joint, Joints, Metrics, RigidMotions, Segmentation, SurfacePoints
from kinehull.pipeline import load_pipeline
from kinehull.recording.mcap_store import read_run
from kinehull.review import replay
from kinehull.runner import RunError, run_pipeline
from kinehull.stage import Context
from kinehull_plugins.evaluation.articulated import joint_error, moved_parts, part_map, segmentation_scores
from kinehull_plugins.studio.body import PART_NAMES
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec, write_dataset

PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "joint.toml"
#: The smallest capture the EM handles at its defaults: at 160x120 the forearm (and at 16 frames
#: or fewer the steps of the exercise) are too small for aligning the moving part alone.
SMALL = StudioSpec(motion="exercise:left_elbow", frames=20, width=320, height=240)
FAST = ["init.max_points=500", "em.aligner.max_points=500", "em.max_iterations=2"]


def quiet(pipeline, out: Path, registry):  # type: ignore[no-untyped-def]
    return run_pipeline(pipeline, out, registry, log=lambda s: None)


@pytest.fixture(scope="module")
def capture_dir(tmp_path_factory) -> Path:
    return write_dataset(StudioCapture(SMALL), tmp_path_factory.mktemp("em") / "cap")


@pytest.fixture(scope="module")
def joint_run(registry, capture_dir):  # type: ignore[no-untyped-def]
    out = capture_dir.parent / "run"
    pipeline, _ = load_pipeline(PIPELINE, registry, FAST, data_dir=capture_dir)
    return out, quiet(pipeline, out, registry)


def test_subset_keeps_the_chosen_points_and_their_segments():
    n, C = 5, 2
    f = {
        "positions": np.arange(n * 3, dtype=np.float64).reshape(n, 3),
        "colors": np.zeros((n, 3), np.float32),
        "camera": np.zeros(n, np.int16),
        "contour": np.zeros(n, np.int32),
        "contour_index": np.arange(n, dtype=np.int32),
        "visible": np.ones((n, C), bool),
        "variance": np.zeros(n, np.float32),
        "segments": np.arange(4 * 6, dtype=np.float64).reshape(4, 2, 3),
        "segment_ray": np.array([0, 2, 2, 4], np.int32),
    }
    pts = SurfacePoints((f,), ("000000",), ("a", "b"))
    sub = pts.subset([np.array([False, False, True, False, True])])
    g = sub.frames[0]
    np.testing.assert_array_equal(g["positions"], f["positions"][[2, 4]])
    np.testing.assert_array_equal(g["segment_ray"], [0, 0, 1])
    np.testing.assert_array_equal(g["segments"], f["segments"][1:])
    with pytest.raises(ValueError, match="expected"):
        pts.subset([np.ones(4, bool)])


def test_a_two_cycle_or_a_drift_is_told_from_labels_still_settling():
    from kinehull_plugins.segmentation.em import tolerance_stop

    total, share = 40_000, 0.002  # at most 80 changes
    assert tolerance_stop([900, 36], 0, total, share, 3) == "2-cycle"  # 36 CSPs flip back and forth
    assert tolerance_stop([900, 36], 18, total, share, 3) == "2-cycle"
    assert tolerance_stop([900, 36], 19, total, share, 3) is None  # more than half new: still settling
    assert tolerance_stop([900, 36], 0, total, 0.0, 3) is None  # off
    assert tolerance_stop([900, 100], 0, total, share, 3) is None  # too many to stop on
    assert tolerance_stop([900, 0], 0, total, share, 3) is None  # a fixed point is no cycle
    assert tolerance_stop([36], None, total, share, 3) is None  # no iteration two before
    # a drift: a few labels move on every iteration, never back
    assert tolerance_stop([900, 40, 30, 16], 46, total, share, 3) == "drift"
    assert tolerance_stop([900, 40, 30, 16], 46, total, share, 0) is None  # off
    assert tolerance_stop([900, 300, 30, 16], 46, total, share, 3) is None  # not three small in a row
    assert tolerance_stop([40, 16], None, total, share, 3) is None


def test_scores_of_joints_and_segmentation_on_known_cases():
    e = joint_error(np.zeros(3), np.array([0.0, 0, 1]), np.array([0.003, 0.004, 0.1]), np.array([0, 0.1, -1.0]))
    assert e.centre_mm == pytest.approx(np.sqrt(0.003**2 + 0.004**2 + 0.1**2) * 1000)
    assert e.line_mm == pytest.approx(5.0)
    assert e.axis_deg == pytest.approx(np.degrees(np.arctan(0.1)))  # sign free
    assert joint_error(np.zeros(3), None, np.ones(3), None).axis_deg is None
    assert moved_parts("left_shoulder") == (1, 2) and moved_parts("left_knee") == (6,)
    pm = part_map(("rest", "arm"), [("left_elbow", 0, 1)])
    assert pm.tolist() == [0, 0, 1, 0, 0, 0, 0, 0, 0]
    assert part_map(PART_NAMES[:2], []).tolist() == [0, 1, -1, -1, -1, -1, -1, -1, -1]
    # true parts: torso, left lower arm x2, unknown; labels: rest, arm, neither, arm
    s = segmentation_scores([np.array([0, 1, -1, 1])], [np.array([0, 2, 2, -1])], pm, 2)
    assert (s.right, s.neither, s.counted) == (1.0, 0.25, 3)
    np.testing.assert_allclose(s.recall, [1.0, 0.5])


def test_em_segments_and_finds_the_elbow(joint_run):
    out, result = joint_run
    init, seg = result.output("init", "segmentation"), result.output("em", "segmentation")
    assert isinstance(seg, Segmentation) and seg.part_names == init.part_names == ("dominant", "other")
    motions = result.output("em", "motions")
    assert isinstance(motions, RigidMotions) and motions.part_names == seg.part_names
    m = result.output("evaluate", "metrics").scalars
    # measured at the second iteration of the 20-frame run with every CSP (docs/joints.md): right
    # 99.9%, neither 14%, recall 64%, the true centre 6 mm from the hinge line, axis 3.6 deg; with
    # 500 CSPs per alignment and 3 iterations: 99.9%, 14%, 65%, 2.6 mm, 3.4 deg. The initialiser
    # alone: right 92%.
    assert m["segmentation_right_pct"] >= 99.0 and m["neither_pct"] <= 20.0, m
    assert m["moving_part_recall_pct"] >= 50.0 and m["joint_line_error_mm"] <= 15.0, m
    assert m["joint_axis_error_deg"] <= 6.0 and m["joint_centre_error_mm"] <= 25.0, m
    truth = result.output("evaluate", "truth")
    assert isinstance(truth, Joints) and truth.joints[0].name == "left_elbow"
    exported = json.loads((out / "artifacts" / "joints.json").read_text())
    j = result.output("joint", "joints").joints[0]
    assert set(exported) == {"joint"} and exported["joint"]["parent"] == "dominant"
    np.testing.assert_allclose(exported["joint"]["centre"], j.centre)
    assert exported["joint"]["axis"] is None if j.axis is None else len(exported["joint"]["axis"]) == 3


def test_every_iteration_is_recorded(joint_run):
    out, result = joint_run
    conv = result.output("em", "convergence")
    assert isinstance(conv, Metrics)
    n = int(conv.scalars["iterations"])
    rec = read_run(out / "run.mcap")
    segs = rec.iterations("em", "segmentation")
    assert len(segs) == len(rec.iterations("em", "motions")) == len(rec.iterations("em", "changes")) == n
    assert segs[-1].same_as(result.output("em", "segmentation"))
    changed = [c.scalars["labels_changed"] for c in rec.iterations("em", "changes")]
    assert changed == conv.arrays["labels_changed"].tolist()
    parts = [c.scalars["parts_changed"] for c in rec.iterations("em", "changes")]
    assert parts == conv.arrays["changed"].tolist() and all(p <= c for p, c in zip(parts, changed))
    if not conv.scalars["converged"]:
        assert any("did not converge" in w for w in result.nodes["em"].warnings)


def test_without_ground_truth_only_residuals_are_reported(joint_run, tmp_path):
    from kinehull_plugins.evaluation.articulated_plugin import ArticulatedEvalParams, ArticulatedEvaluator

    _, result = joint_run
    ctx = Context("evaluate", tmp_path, None, lambda *a: None, None, None)  # type: ignore[arg-type]
    out = ArticulatedEvaluator(ArticulatedEvalParams()).run(ctx, joints=result.output("joint", "joints"))
    assert out["truth"] is None and set(out["metrics"].scalars) == {"joint_residual_mm"}
    assert any("no ground truth" in w for w in ctx.warnings)


def test_a_rigid_turntable_is_refused_naming_the_capture(registry, tmp_path):
    spec = StudioSpec(motion="turntable:5", frames=5, width=160, height=120)
    cap = write_dataset(StudioCapture(spec), tmp_path / "turntable")
    pipeline, _ = load_pipeline(PIPELINE, registry, data_dir=cap)
    with pytest.raises(RunError, match=rf"node 'init'.*capture {cap}.*nothing seems to move"):
        quiet(pipeline, tmp_path / "run", registry)


def test_a_too_short_capture_is_refused(registry, tmp_path):
    small = ["source.frames=4", "source.width=160", "source.height=120", "source.motion=exercise:left_shoulder"]
    pipeline, _ = load_pipeline(PIPELINE, registry, small)
    with pytest.raises(RunError, match=r"node 'em'.*4 frame\(s\) 000000\.\.000003\) is too short.*min_frames=5"):
        quiet(pipeline, tmp_path / "run", registry)


def test_a_vanished_part_is_an_error_naming_part_and_frame(registry, joint_run, tmp_path):
    out, _ = joint_run
    with pytest.raises(RunError, match=r"iteration 0: part 'dominant' has fewer than 100000 CSPs in frame\(s\) 000000"):
        replay(out, "em", tmp_path / "run", registry, ["em.min_points=100000"])


def test_joints_json_of_a_ball_joint_has_no_axis(tmp_path):
    from kinehull_plugins.exporters.json_files import joints_json

    ball = Joint("hip", 0, 5, np.array([0.1, 0, 1]), None, 2.0, 3, np.array([3.0, 2, 1]), "none", "torso", "thigh")
    assert joints_json(Joints((ball,))) == {
        "hip": {"centre": [0.1, 0.0, 1.0], "axis": None, "residual_mm": 2.0, "parent": "torso", "child": "thigh"}
    }


def test_two_parts_without_a_common_point_are_reported():
    """Measured signal (docs/joints.md): the best point's Eq. 8 mismatch is 5-23 mm for the EM's
    motions of one moving joint, 154 mm when the shoulder and the elbow both move."""
    from kinehull.geometry.rigid import rotvec_matrix, to_matrix
    from kinehull_plugins.joints.plugin import JointParams, SvdJoint

    F = 12
    angles = np.linspace(0, 1.2, F)
    centre = np.array([0.2, 0.0, 1.4])

    def about(c: np.ndarray, w: np.ndarray) -> np.ndarray:
        R = rotvec_matrix(w)
        return to_matrix(R, c - R @ c)

    still = np.tile(np.eye(4), (F, 1, 1))
    jointed = np.stack([about(centre, np.array([0.3, 0.0, 1.0]) * a) for a in angles])
    # the centre of rotation slides 72 cm over the capture: no point moves with both parts
    sliding = np.stack([about(centre + [0, 0.6 * a, 0], np.array([0.3, 0.0, 1.0]) * a) for a in angles])
    names = tuple(f"{k:06d}" for k in range(F))
    for poses, warned in ((jointed, False), (sliding, True)):
        motions = RigidMotions(np.stack([still, poses]), ("body", "arm"), names, 0, np.zeros((2, F)))
        ctx = Context("joint", Path("."), None, lambda *a: None, None, None)  # type: ignore[arg-type]
        SvdJoint(JointParams()).run(ctx, motions=motions)
        assert any("no point moves with both parts" in w for w in ctx.warnings) == warned, ctx.warnings
