"""The tracker's output looked at: joint-angle curves and their PNG (the paper's Fig. 8), the tracked
model drawn over the camera images in rerun, and the limbs' share inside the silhouettes."""

import struct

import numpy as np
import pytest
import rerun as rr
import rerun.chunk
from scipy.spatial.transform import Rotation

from kinehull.artifacts import CameraRig, PoseOverlay, Poses
from kinehull.geometry.camera import Camera, look_at
from kinehull.stage import Context
from kinehull_plugins.evaluation.angle_plots import joint_angles, plot_joint_angles, recovered_joints
from kinehull_plugins.evaluation.mocap_views import MocapViews, silhouette_hits
from kinehull_plugins.model.truth import true_body_model
from kinehull_plugins.sources.studio import studio_outputs
from kinehull_plugins.studio.body import ArticulatedHuman
from kinehull_plugins.studio.capture import StudioSpec
from kinehull_plugins.tracker.accuracy import pose_accuracy
from kinehull_plugins.tracker.model import studio_model


@pytest.fixture(scope="module")
def human():
    return ArticulatedHuman()


def clip(human, frames=12, seed=0):
    """A smooth synthetic motion of every DOF (joint rotations under 180 degrees)."""
    t = np.linspace(0, 1, frames)[:, None]
    P = np.tile(human.rest_pose(), (frames, 1))
    P[:, 6:] += 0.8 * np.sin(2 * np.pi * t * (1 + np.arange(P.shape[1] - 6)) / 4 + seed)
    return P


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_joint_angles_are_the_hinge_angles_and_the_ball_joints_rotation_angles(human):
    P = clip(human)
    a = joint_angles(human.tree, P)
    slices = list(human.tree.dof_slices().values())[2:]
    for j, sl in enumerate(slices):
        if human.tree.is_hinge[j]:
            np.testing.assert_allclose(a.angle_deg[:, j], np.degrees(P[:, sl.start]), atol=1e-9)
            assert np.isnan(a.components_deg[:, j]).all()
        else:
            np.testing.assert_allclose(a.angle_deg[:, j], np.degrees(np.linalg.norm(P[:, sl], axis=1)), atol=1e-9)
            np.testing.assert_allclose(a.components_deg[:, j], np.degrees(P[:, sl]), atol=1e-9)


def test_angle_curves_differ_by_at_most_the_angle_error(human):
    """Triangle inequality: a ball joint's curves (angle from the reference) differ by no more than
    the geodesic error the accuracy table reports; a hinge's by exactly its error."""
    true, est = clip(human), clip(human) + np.random.default_rng(1).normal(0, 0.05, (12, 22))
    acc = pose_accuracy(human.tree, est, human.tree, true)
    gap = np.abs(joint_angles(human.tree, est).angle_deg - joint_angles(human.tree, true).angle_deg)
    hinge = human.tree.is_hinge
    assert (gap[:, ~hinge] <= acc.angle_deg[:, ~hinge] + 1e-9).all()
    np.testing.assert_allclose(gap[:, hinge], acc.angle_deg[:, hinge], atol=1e-9)


def test_joint_angle_plot_is_a_png(human, tmp_path):
    a = joint_angles(human.tree, clip(human))
    path = plot_joint_angles(a, a, tmp_path / "sub" / "angles.png", np.ones(8), 30.0)
    w, h = png_size(path)
    assert 800 <= w <= 2000 and 300 <= h <= 1200 and path.stat().st_size > 20_000


def test_bone_segments_join_parent_and_child_origins_and_reach_the_tips(human):
    P = clip(human, 3)
    ends = studio_model(human, 60).tips()
    poses = Poses(human.tree, ("a", "b", "c"), P, ("torso",), np.zeros((3, 1)), 30.0, ends)
    bones = poses.bone_segments()
    origins = poses.part_poses[..., :3, 3]
    J = len(human.tree.joint_names)
    np.testing.assert_allclose(bones[:, :J, 0], origins[:, list(human.tree.parents)])
    np.testing.assert_allclose(bones[:, :J, 1], poses.joint_positions)
    leaves, tips = poses.end_positions()
    assert bones.shape == (3, J + len(leaves), 2, 3)
    np.testing.assert_allclose(bones[:, J:, 1], tips)


def camera(name, width):
    R, T = look_at(np.array([3.0, 0.5, 1.2]), np.array([0.0, 0.0, 1.0]))
    K = np.array([[1.2 * width, 0, width / 2], [0, 1.2 * width, 0.375 * width], [0, 0, 1]])
    return Camera(name, width, width * 3 // 4, K, R, T, np.zeros(5))


def logged(path, entity, column):
    """Per frame the rows of ``column`` logged at ``entity`` in the recording ``path``."""
    out = {}
    for chunk in rerun.chunk.RrdReader(str(path)).stream().collect().stream():
        if chunk.entity_path == entity and not chunk.is_static:
            d = chunk.to_record_batch().to_pydict()
            out |= {f: np.array(v) for f, v in zip(d["frame"], d[column])}
    return out


def test_overlay_records_round_trip_and_draws_projections_over_the_images(tmp_path):
    rig = CameraRig((camera("a", 320), camera("b", 1280)))  # b's images are drawn at half size
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.3, -0.3, 0.6], [0.3, 0.3, 1.6], (2, 5, 3))
    bones = rng.uniform([-0.3, -0.3, 0.6], [0.3, 0.3, 1.6], (2, 3, 2, 3))
    joints = bones[:, :, 1]
    overlay = PoseOverlay("source/sequence", rig, ("f0", "f1"), points, np.array([0, 0, 1, 2, 2]), bones, joints)
    back = PoseOverlay.from_records(list(overlay.to_records()))
    assert back.same_as(overlay) and back.images == "source/sequence" and back.rig.same_as(rig)
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "o.rrd"))
    overlay.log_rerun(rec, "A/views/overlay")  # a run drawn under a prefix (compare) keeps it
    rec.flush()
    rec.disconnect()
    rrd = tmp_path / "o.rrd"
    scale = {"a": 1.0, "b": 0.5}
    for cam in rig.cameras:
        base = f"/A/source/sequence/cameras/{cam.name}/image/tracked"
        drawn = logged(rrd, f"{base}/parts", "Points2D:positions")
        for k in (0, 1):
            want = cam.project(overlay.points[k].astype(np.float64)) * scale[cam.name] + 0.5
            np.testing.assert_allclose(drawn[k], want, rtol=1e-5)
        strips = logged(rrd, f"{base}/skeleton", "LineStrips2D:strips")
        want = cam.project(overlay.bones[1].reshape(-1, 3).astype(np.float64)) * scale[cam.name] + 0.5
        np.testing.assert_allclose(np.concatenate(list(strips[1])).reshape(-1, 2), want, rtol=1e-5)
        assert len(logged(rrd, f"{base}/joints", "Points2D:positions")[0]) == 3
    assert len(logged(rrd, "/A/views/overlay/parts", "Points3D:positions")) == 2


def test_points_off_the_silhouette_or_the_image_miss_it():
    cam = camera("a", 320)
    mask = np.zeros((240, 320), bool)
    mask[100:140, 150:170] = True
    centre = np.linalg.solve(cam.R, np.array([0, 0, 3.0]) - cam.T)  # on the optical axis
    uv0 = cam.project(centre[None])[0]
    mask[:] = False
    u, v = np.round(uv0).astype(int)
    mask[v - 5 : v + 5, u - 5 : u + 5] = True
    sideways = centre + cam.R[0] * 1.0  # a metre to the camera's right, 3 m away: off the blob
    behind = cam.center - cam.R[2]
    far = centre + cam.R[0] * 50.0  # outside the image
    hits = silhouette_hits([cam, cam], [mask, ~mask], np.stack([centre, sideways, behind, far]))
    assert hits[:, 0].tolist() == [True, False, False, False]
    assert hits[:, 1].tolist() == [False, True, False, False]


def test_a_limb_swung_away_from_its_pose_leaves_the_silhouettes(human, tmp_path):
    spec = StudioSpec(motion="exercise:left_knee", frames=2, width=160, height=120, light=None)
    sequence, gt = studio_outputs(spec)
    truth = gt.arrays["joint_params"]
    model = true_body_model(human, human.rest_pose(), 250)
    stage = MocapViews(MocapViews.Params())
    ctx = Context("views", tmp_path, None, lambda *a: None, None, None)  # type: ignore[arg-type]

    def shares(params):
        no_tips = np.full((9, 3), np.nan)
        poses = Poses(human.tree, sequence.frame_names, params, ("torso",), np.zeros((2, 1)), 30.0, no_tips)
        out = stage.run(ctx, poses, model, sequence)
        assert out["overlay"].images == "source/sequence"  # not wired: the mocap pipeline's source
        return out["metrics"].scalars

    good = shares(truth)
    wrong = truth.copy()
    wrong[:, human.tree.dof_slices()["right_shoulder"]] = Rotation.from_euler("x", 100, degrees=True).as_rotvec()
    bad = shares(wrong)
    assert good["silhouette_share_right_shoulder"] > 0.85 and good["silhouette_share_min"] > 0.8
    assert bad["silhouette_share_right_shoulder"] < 0.5
    assert bad["silhouette_share_left_hip"] == good["silhouette_share_left_hip"]


def test_recoveries_mark_their_limbs_joints(human, tmp_path):
    P = clip(human, 4)
    ends = np.full((9, 3), np.nan)
    limbs = ("torso", "left_shoulder", "right_hip")
    poses = Poses(
        human.tree, tuple("abcd"), P, limbs, np.ones((4, 3)), 30.0, ends, recoveries=((1, "right_hip"), (2, "torso"))
    )
    assert recovered_joints(poses.tree, poses.recoveries) == [(1, "right_hip"), (1, "right_knee")]
    a = joint_angles(human.tree, P)
    assert (
        png_size(plot_joint_angles(a, a, tmp_path / "a.png", marks=recovered_joints(poses.tree, poses.recoveries)))[0]
        > 800
    )
