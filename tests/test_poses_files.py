"""Poses artifact round trip; BVH re-read by the studio's parser and by pybvh; TRC round trip."""

import dataclasses
import json

import numpy as np
import pytest
import rerun
import rerun as rr
from scipy.spatial.transform import Rotation

from kinehull.artifacts import Poses
from kinehull.artifacts.codec import decode, encode
from kinehull.io.mocap_files import WORLD_TO_YUP, bvh_channels, bvh_node_order, read_trc, write_bvh, write_trc
from kinehull_plugins.studio.body import ArticulatedHuman
from kinehull_plugins.studio.bvh import parse_bvh
from kinehull_plugins.tracker.model import studio_model


@pytest.fixture(scope="module")
def poses() -> Poses:
    h = ArticulatedHuman()
    rng = np.random.default_rng(7)
    params = h.rest_pose() + rng.normal(0, 0.6, (5, 22))
    params[:, :3] = Rotation.random(5, random_state=3).as_rotvec()  # any heading and tilt
    err = rng.uniform(5, 20, (5, 5))
    ends = studio_model(h, 100).tips()
    names = ("torso", "left_shoulder", "right_shoulder", "left_hip", "right_hip")
    return Poses(h.tree, tuple(f"{k:06d}" for k in range(5)), params, names, err, 30.0, ends, "hierarchical")


def angle_deg(Ra, Rb):
    return np.degrees(Rotation.from_matrix(np.swapaxes(Ra, -1, -2) @ Rb).magnitude())


def test_records_round_trip_and_json(poses, tmp_path):
    back = Poses.from_records(list(poses.to_records()))
    assert back.same_as(poses) and back.fps == 30.0 and back.limb_names == poses.limb_names
    d = json.loads(json.dumps(poses.to_json()))
    assert d["frames"] == list(poses.frame_names)
    np.testing.assert_allclose(np.array(d["joints"]["left_knee"]), poses.joint_positions[:, 5], atol=0)
    assert list(d["dof"]) == poses.tree.dof_names() and len(d["dof"]["left_elbow.flex"]) == 5


def test_recoveries_round_trip_and_old_files_load(poses):
    rec = dataclasses.replace(poses, recoveries=((1, "right_hip"), (3, "left_shoulder")))
    meta, arrays = decode(encode(*next(rec.to_records())))
    back = Poses.from_records([(meta, arrays)])
    assert back.recoveries == ((1, "right_hip"), (3, "left_shoulder")) and back.same_as(rec)
    assert rec.to_json()["recoveries"] == [
        {"frame": "000001", "limb": "right_hip"},
        {"frame": "000003", "limb": "left_shoulder"},
    ]
    del meta["recoveries"]  # a file written before the field existed
    assert Poses.from_records([(meta, arrays)]).recoveries == ()
    with pytest.raises(ValueError, match="recovery"):
        dataclasses.replace(poses, recoveries=((5, "right_hip"),))
    with pytest.raises(ValueError, match="recovery"):
        dataclasses.replace(poses, recoveries=((0, "tail"),))


def test_check_names_a_limb_whose_error_jumps(poses):
    err = np.full_like(poses.limb_error, 10.0)
    err[3, 2] = 40.0
    p = Poses(poses.tree, poses.frame_names, poses.params, poses.limb_names, err, 30.0, poses.ends)
    (msg,) = p.check()
    assert "right_shoulder" in msg and "000003" in msg
    assert poses.check() == []


def test_poses_draw_skeleton_and_error_series(poses, tmp_path):
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "p.rrd"))
    poses.log_rerun(rec, "poses")
    rec.flush()
    rec.disconnect()
    summary = rerun.chunk.RrdReader(str(tmp_path / "p.rrd")).stream().collect().summary()
    assert "LineStrips3D" in summary and "Points3D" in summary and "Scalars" in summary


def test_recoveries_are_marked_in_the_recording(poses, tmp_path):
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "p.rrd"))
    marked = dataclasses.replace(poses, recoveries=((1, "right_hip"), (3, "right_hip"), (3, "left_shoulder")))
    marked.log_rerun(rec, "p")
    rec.flush()
    rec.disconnect()
    logs, marks = [], {}
    for chunk in rerun.chunk.RrdReader(str(tmp_path / "p.rrd")).stream().collect().stream():
        entity = chunk.entity_path
        if entity == "/p/recoveries" or (entity.startswith("/p/recovered/") and not chunk.is_static):
            batch = chunk.to_record_batch()
            column = "TextLog:text" if entity == "/p/recoveries" else "Scalars:scalars"
            rows = list(zip(batch.column("frame").to_pylist(), batch.column(column).to_pylist()))
            (logs if column == "TextLog:text" else marks.setdefault(chunk.entity_path, [])).extend(rows)
    assert sorted(logs) == [
        (1, ["frame 000001: right_hip re-acquired"]),
        (3, ["frame 000003: left_shoulder re-acquired"]),
        (3, ["frame 000003: right_hip re-acquired"]),
    ]
    hip = poses.limb_names.index("right_hip")
    assert marks["/p/recovered/right_hip"] == [(1, [poses.limb_error[1, hip]]), (3, [poses.limb_error[3, hip]])]
    assert set(marks) == {"/p/recovered/right_hip", "/p/recovered/left_shoulder"}


def test_bvh_read_back_by_the_studio_parser(poses, tmp_path):
    path = write_bvh(tmp_path / "poses.bvh", poses.tree, poses.params, poses.fps, poses.ends)
    clip = parse_bvh(path)
    order = bvh_node_order(poses.tree)
    assert clip.names == [poses.tree.part_names[p] for p in order] and clip.fps == pytest.approx(30.0, rel=1e-9)
    # World joint positions: the BVH's forward kinematics equals the tree's (cm, Y up -> m, Z up).
    P, G = clip.global_transforms()
    A = WORLD_TO_YUP
    world = (P / 100.0) @ A  # row-wise A^T, A its own inverse
    origins = poses.part_poses[..., :3, 3]
    np.testing.assert_allclose(world, origins[:, order], atol=1e-9)
    # Local rotations: each node's BVH rotation is its joint rotation (root: the torso's).
    R, _ = clip.local_transforms()
    ours = np.concatenate(
        [Rotation.from_rotvec(poses.params[:, :3]).as_matrix()[:, None], poses.tree.joint_rotations(poses.params)], 1
    )
    row = {0: 0} | {c: 1 + j for j, c in enumerate(poses.tree.children)}
    assert angle_deg(R, A @ ours[:, [row[p] for p in order]] @ A).max() < 1e-6


def test_bvh_read_back_by_pybvh(poses, tmp_path):
    pybvh = pytest.importorskip("pybvh")
    path = write_bvh(tmp_path / "poses.bvh", poses.tree, poses.params, poses.fps, poses.ends)
    b = pybvh.read_bvh_file(str(path))
    order = bvh_node_order(poses.tree)
    assert list(b.joint_names) == [poses.tree.part_names[p] for p in order]
    assert b.frame_time == pytest.approx(1 / 30.0, abs=1e-12) and b.frame_count == len(poses)
    rows = bvh_channels(poses.tree, poses.params)
    np.testing.assert_allclose(b.root_pos, rows[:, :3], atol=1e-6)
    # Channels as pybvh read them (its Euler orders are those of the file) against what we meant.
    assert all(o == "ZXY" for o in b.euler_orders)
    read = np.degrees(b.joint_angles)  # (F, P, 3) radians in pybvh, channel order
    assert np.abs(read.reshape(len(poses), -1) - rows[:, 3:]).max() < 1e-6
    R_read = Rotation.from_euler("ZXY", read.reshape(-1, 3), degrees=True).as_matrix().reshape(len(poses), -1, 3, 3)
    ours = np.concatenate(
        [Rotation.from_rotvec(poses.params[:, :3]).as_matrix()[:, None], poses.tree.joint_rotations(poses.params)], 1
    )
    row = {0: 0} | {c: 1 + j for j, c in enumerate(poses.tree.children)}
    A = WORLD_TO_YUP
    assert angle_deg(R_read, A @ ours[:, [row[p] for p in order]] @ A).max() < 1e-6


def test_trc_round_trip(poses, tmp_path):
    names = ["root", *poses.tree.joint_names]
    X = np.concatenate([poses.params[:, None, 3:6], poses.joint_positions], axis=1)
    path = write_trc(tmp_path / "poses.trc", names, X, 30.0)
    text = path.read_text().splitlines()
    assert text[0].startswith("PathFileType\t4\t(X/Y/Z)") and text[3].startswith("Frame#\tTime\troot")
    back_names, back, rate = read_trc(path)
    assert back_names == names and rate == 30.0
    np.testing.assert_allclose(back, X, atol=1e-6)


def test_poses_json_is_strict_with_a_frame_without_a_pose(poses, tmp_path):
    from types import SimpleNamespace

    from kinehull_plugins.exporters.mocap_files import PosesJson, PosesJsonParams

    params = poses.params.copy()
    params[2] = np.nan  # the subject out of view in frame 2
    gap = dataclasses.replace(poses, params=params)
    PosesJson(PosesJsonParams()).run(SimpleNamespace(artifact_dir=tmp_path), gap)  # type: ignore[arg-type]
    text = (tmp_path / "poses.json").read_text()
    d = json.loads(text, parse_constant=lambda c: pytest.fail(f"poses.json holds {c}"))
    assert d["dof"]["left_elbow.flex"][2] is None and d["joints"]["left_knee"][2] == [None, None, None]
    assert d["joints"]["left_knee"][1] is not None
