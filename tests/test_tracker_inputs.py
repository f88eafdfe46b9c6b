"""The tracker's bad inputs (issue 10): each a clear error or a warning naming the frames."""

import dataclasses
import json

import numpy as np
import pytest

from kinehull.artifacts import CameraRig, FrameViews, MultiViewSequence, read_model, write_model
from kinehull.geometry.kinematics import KinematicTree
from kinehull.stage import Context, StageError
from kinehull_plugins.exporters.mocap_files import PosesBvh
from kinehull_plugins.model.truth import true_body_model
from kinehull_plugins.studio.body import BODY_SHAPE, ArticulatedHuman
from kinehull_plugins.studio.bvh import parse_bvh
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec
from kinehull_plugins.studio.render import render_frame
from kinehull_plugins.tracker.accuracy import pose_accuracy
from kinehull_plugins.tracker.inputs import frame_gaps, name_frames, skeleton_mismatch, views_of_subject
from kinehull_plugins.tracker.plugin import HierarchicalTracker, TrackerParams
from kinehull_plugins.tracker.track import _guess


@dataclasses.dataclass
class Views:
    """A loader over frames rendered beforehand."""

    frames: list

    def __call__(self, k: int) -> FrameViews:
        return self.frames[k]


def context(tmp_path) -> Context:
    return Context("track", tmp_path, lambda f, xs: [f(x) for x in xs], lambda *a: None, lambda *a: None, None)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def scene():
    """A standing subject seen by 6 of a ring's 8 cameras at 160x120, a model built with 8, and
    frames 000000, 000001, 000003 (000002 missing), 000004 (the subject 20 m away: out of every
    view), 000005 (back)."""
    cap = StudioCapture(StudioSpec(motion="turntable:0", frames=1, width=160, height=120, light=None))
    h = ArticulatedHuman()
    model = dataclasses.replace(true_body_model(h, h.rest_pose(), 150), n_cameras=8)
    cams = tuple(cap.true_cameras[:6])
    frames = []
    for k in range(5):
        pose = h.rest_pose()
        pose[3] += 0.005 * k + (20.0 if k == 3 else 0.0)
        fr = render_frame(h, pose, cams, light=None)
        frames.append(FrameViews(tuple(fr.images), tuple(fr.masks)))
    seq = MultiViewSequence(CameraRig(cams), ["000000", "000001", "000003", "000004", "000005"], Views(frames))
    return model, seq


def test_a_model_with_other_part_names_is_refused(scene, tmp_path):
    model, seq = scene
    t = model.tree
    renamed = KinematicTree(("chest", *t.part_names[1:]), t.joint_names, t.parents, t.children, t.offsets, t.hinge_axes)
    bad = dataclasses.replace(model, tree=renamed)
    with pytest.raises(StageError, match=r"missing torso; unexpected chest.*track.skeleton=any"):
        HierarchicalTracker(TrackerParams()).run(context(tmp_path), bad, seq)
    assert skeleton_mismatch(model.tree, BODY_SHAPE) is None
    hinge = t.hinge_axes.copy()
    hinge[1] = np.nan  # the left elbow a ball joint
    other = KinematicTree(t.part_names, t.joint_names, t.parents, t.children, t.offsets, hinge)
    assert "'left_elbow' is a ball joint" in skeleton_mismatch(other, BODY_SHAPE)


def test_camera_count_is_kept_with_the_model(tmp_path):
    h = ArticulatedHuman()
    model = dataclasses.replace(true_body_model(h, h.rest_pose(), 30), n_cameras=8)
    path, _ = write_model(model, tmp_path)
    assert read_model(path).n_cameras == 8
    header = json.loads(path.read_text())
    del header["n_cameras"]  # a file written before the count was kept
    path.write_text(json.dumps(header))
    assert read_model(path).n_cameras == 0


def test_fewer_cameras_gaps_and_a_subject_out_of_view_are_named(scene, tmp_path):
    model, seq = scene
    ctx = context(tmp_path)
    params = TrackerParams(initial="reference", levels=1, reweights=1, max_iters=10)
    poses = HierarchicalTracker(params).run(ctx, model, seq)["poses"]
    said = "\n".join(ctx.warnings)
    assert "6 cameras, fewer than the 8" in said
    assert "frames missing between 000001 and 000003 (1 at the clip's step of 1)" in said
    assert "out of the capture volume" in said and "frame(s) 000004: no pose" in said
    assert np.isnan(poses.params[3]).all() and np.isfinite(poses.params[[0, 1, 2, 4]]).all()
    # tracking goes on after the gap: frame 000005 from the poses before it
    err = np.linalg.norm(poses.joint_positions[4] - model.tree.joint_centres(model.reference_pose), axis=-1)
    assert err.max() < 0.03, err
    # the frame without a pose: left out of the accuracy, held in the BVH (which has no missing value)
    truth = np.repeat(model.reference_pose[None], 5, axis=0)
    acc = pose_accuracy(model.tree, poses.params, model.tree, truth)
    assert np.isnan(acc.position_mm[3]).all() and np.isfinite(list(acc.scalars().values())).all()
    ctx.warnings.clear()
    PosesBvh(PosesBvh.Params()).run(ctx, poses)
    assert (
        parse_bvh(tmp_path / "poses.bvh").motion.shape[0] == 5 and "hold the nearest pose (000004)" in ctx.warnings[0]
    )


def test_frame_names_and_views():
    assert frame_gaps(["f000", "f001", "f002"]) == []
    (line,) = frame_gaps(["f000", "f002", "f008", "f010"])  # step 2: three frames missing after f002
    assert "between f002 and f008 (2 at the clip's step of 2)" in line
    assert "do not increase" in frame_gaps(["a1", "a2", "a2", "a3"])[0]
    assert frame_gaps(["left", "right"]) == []
    assert name_frames([f"{k:03d}" for k in range(8)], np.array([0, 1, 1, 1, 0, 1, 0, 0], bool)) == "001-003, 005"
    masks = np.zeros((3, 10, 12), bool)
    masks[0, 3:6, 4:7] = True  # inside
    masks[1, 0:4, 4:7] = True  # touches the top
    seen, cut = views_of_subject(masks)
    assert seen.tolist() == [True, True, False] and cut.tolist() == [False, True, False]


def test_prediction_spans_a_gap_at_constant_velocity():
    poses = np.zeros((3, 22))
    poses[1, 3] = 0.01  # 1 cm a frame
    times = np.array([0.0, 1.0, 4.0])
    guess = _guess(poses, [0, 1], 4.0, times, poses[0], 1.0)  # two frames missing
    assert guess[3] == pytest.approx(0.04)


def test_hinge_errors_and_curves_are_wrapped():
    """A hinge 2 pi (or 4 pi) off the truth is the same pose: no angle error, the same curve."""
    from kinehull_plugins.evaluation.angle_plots import joint_angles
    from kinehull_plugins.studio.body import BODY_SHAPE
    from kinehull_plugins.tracker.accuracy import wrap_angle_rad

    tree = BODY_SHAPE
    slices = list(tree.dof_slices().values())[2:]
    true = np.zeros((3, tree.n_dof))
    true[:, 3:6] = [0.1, 0.2, 1.0]
    hinge_dofs = [slices[j].start for j in np.flatnonzero(tree.is_hinge)]
    true[:, hinge_dofs] = np.radians(40.0)
    est = true.copy()
    est[0, hinge_dofs] += 2 * np.pi
    est[1, hinge_dofs] -= 4 * np.pi
    est[2, hinge_dofs] += np.radians(10.0) + 2 * np.pi
    acc = pose_accuracy(tree, est, tree, true)
    np.testing.assert_allclose(acc.angle_deg[:2][:, tree.is_hinge], 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.angle_deg[2][tree.is_hinge], 10.0, atol=1e-9)
    curves = joint_angles(tree, est[:2]).angle_deg[:, tree.is_hinge]
    np.testing.assert_allclose(curves, 40.0, atol=1e-9)
    np.testing.assert_allclose(wrap_angle_rad(np.array([np.pi, -np.pi, 3 * np.pi, 0.5])), [np.pi, np.pi, np.pi, 0.5])
