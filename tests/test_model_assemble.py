"""The body-model assembly (kinehull_plugins.model.assemble) on the studio subject's exact surface:
exact joints and exact moving/still sets give the true tree and (nearly) every point on its part."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.artifacts import SurfacePoints
from kinehull.geometry.rigid import invert, to_matrix, to_reference
from kinehull_plugins.joints.anchor import centre_on_axis
from kinehull_plugins.model.assemble import (
    ExerciseResult,
    assemble,
    flexion_sign,
    informative_frames,
    joint_depths,
    pose_subtree,
    subtree_labels,
    transform_exercise,
)
from kinehull_plugins.model.plugin import BODY_SHAPE, merged_into_first
from kinehull_plugins.model.truth import tree_at_pose
from kinehull_plugins.studio.body import JOINT_CHILD, JOINT_NAMES, JOINT_PARENT, ArticulatedHuman
from kinehull_plugins.studio.motions import exercise


def subtree(j: int) -> set[int]:
    parts = {JOINT_CHILD[j]}
    for parent, child in zip(JOINT_PARENT, JOINT_CHILD):
        if parent in parts:
            parts.add(child)
    return parts


def surface(subject: ArticulatedHuman, pose: np.ndarray, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """World surface samples at ``pose`` and their part indices."""
    T = subject.forward(pose)
    xs, parts = [], []
    for p in range(9):
        local, _ = subject.sample_surface(p, n, seed=p)
        xs.append(local @ T[p, :3, :3].T + T[p, :3, 3])
        parts.append(np.full(len(local), p))
    return np.concatenate(xs), np.concatenate(parts)


def test_assembly_from_exact_exercises_gives_the_true_model() -> None:
    subject = ArticulatedHuman()
    rest = subject.rest_pose()
    ref_points, ref_parts = surface(subject, rest)
    exercises = {}
    for j, name in enumerate(JOINT_NAMES):
        poses = exercise(name, 12, seed=j)  # the limb anywhere in its range, the body swayed a little
        x, parts = surface(subject, poses[0], 1000)
        moving = np.isin(parts, list(subtree(j)))
        T = subject.forward(poses)
        hinge = subject.tree.is_hinge[j]
        axis = T[0, JOINT_PARENT[j], :3, :3] @ subject.tree.hinge_axes[j] if hinge else None
        local = ExerciseResult(subject.joint_centres(poses[0])[j], axis, 0.0, x[moving], x[~moving])
        G = subject.forward(rest)[0] @ invert(T[0, 0])  # the torso's place in the exercise -> in the reference
        ex = transform_exercise(local, G)
        # the child's motion relative to the still body, frame t against frame 0, in the reference frame
        M = T @ np.linalg.inv(T[0])[None]
        rel = np.linalg.inv(M[:, 0]) @ M[:, JOINT_CHILD[j]]
        candidates = G[None] @ rel @ invert(G)[None]
        posed = pose_subtree(ex.moving, candidates, ref_points, ex.centre, 0.05)
        if hinge:  # the exercise bends the limb the body's way: the true axis stays, a reversed one turns
            assert flexion_sign(candidates, ex.moving, posed, ex.centre, ex.axis) == 1.0, name
            assert flexion_sign(candidates, ex.moving, posed, ex.centre, -ex.axis) == -1.0, name
        exercises[name] = ExerciseResult(ex.centre, ex.axis, 0.0, posed, ex.still)
    labels = subtree_labels(ref_points, BODY_SHAPE, exercises, 0.05)
    assert (labels == ref_parts).mean() > 0.95  # the misses lie at the joints, between sparse samples
    centres = np.array([exercises[n].centre for n in JOINT_NAMES])
    axes = np.array([np.full(3, np.nan) if e.axis is None else e.axis for e in exercises.values()])
    root = subject.forward(rest)[0, :3, 3]
    built = assemble(BODY_SHAPE, ref_points, labels, centres, axes, root)
    truth, _ = tree_at_pose(subject.tree, rest)
    np.testing.assert_allclose(built.tree.offsets, truth.offsets, atol=1e-9)
    np.testing.assert_allclose(built.tree.hinge_axes, truth.hinge_axes, atol=1e-9)
    T = subject.forward(rest)
    for p, rows in enumerate(built.rows):
        np.testing.assert_allclose(built.points[p] + T[p, :3, 3], ref_points[rows])


def test_joint_depths_and_deepest_subtree_wins() -> None:
    assert joint_depths(BODY_SHAPE).tolist() == [1, 2, 1, 2, 1, 2, 1, 2]
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    far = np.array([[9.0, 9, 9]])
    exercises = {
        "left_shoulder": ExerciseResult(np.zeros(3), None, 0.0, pts[1:], pts[:1]),
        "left_elbow": ExerciseResult(np.zeros(3), np.array([0, 0, 1.0]), 0.0, pts[2:], pts[:2]),
        "right_hip": ExerciseResult(np.zeros(3), None, 0.0, far, pts),
    }
    assert subtree_labels(pts, BODY_SHAPE, exercises, 0.5).tolist() == [0, 1, 2]


def test_a_hinge_centre_moves_along_its_axis_to_the_middle_of_the_limb() -> None:
    rng = np.random.default_rng(0)
    s = rng.uniform(-0.15, 0.15, 4000)  # a limb: a cylinder of radius 4 cm along x
    phi = rng.uniform(0, 2 * np.pi, 4000)
    limb = np.stack([s, 0.04 * np.cos(phi), 0.04 * np.sin(phi)], axis=1)
    axis = np.array([0.0, 1.0, 0.0])  # the hinge crosses the limb at the origin
    found = centre_on_axis(np.array([0.0, 0.012, 0.0]), axis, limb, 0.03)
    assert np.linalg.norm(found) < 1e-3
    assert np.array_equal(centre_on_axis(np.ones(3), axis, limb, 0.03), np.ones(3))  # no points near: unchanged


def test_a_sparse_reference_centres_its_hinge_from_the_exercise_frames() -> None:
    """At 160x120 the reference frame held 1 to 6 CSPs near a hinge's line, too few to centre it
    (the demo's left knee stayed 20 mm off along its axis); every exercise frame, brought back by
    the still part's motion, adds its CSPs: the limb bent about the axis keeps each point's place
    along it."""
    rng = np.random.default_rng(2)

    def limb(n: int) -> tuple[np.ndarray, np.ndarray]:  # a cylinder of radius 4 cm along z, hinge axis x at 0
        s, phi = rng.uniform(-0.2, 0.2, n), rng.uniform(0, 2 * np.pi, n)
        x = np.stack([0.04 * np.cos(phi), 0.04 * np.sin(phi), s], axis=1)
        return x, s < 0  # below the joint: the moving part

    axis = np.array([1.0, 0.0, 0.0])
    start = np.array([0.02, 0.0, 0.0])  # the fit put the centre 2 cm off along the axis
    reference, _ = limb(60)
    assert np.array_equal(centre_on_axis(start, axis, reference, 0.03), start)  # too few points near: unchanged
    frames, still = [], []
    for k in range(8):
        x, moving = limb(400)
        bend = to_matrix(Rotation.from_rotvec(np.radians(12.0 * k) * axis).as_matrix(), np.zeros(3))
        x[moving] = x[moving] @ bend[:3, :3].T
        sway = to_matrix(Rotation.from_rotvec([0.0, 0.0, np.radians(k)]).as_matrix(), np.array([0.01 * k, 0.0, 0.0]))
        frames.append(x @ sway[:3, :3].T + sway[:3, 3])
        still.append(sway)
    around = to_reference(frames, np.stack(still))  # as the builder brings an exercise's frames back
    found = centre_on_axis(start, axis, np.concatenate([reference, around]), 0.03)
    assert np.linalg.norm(found) < 2e-3


def test_reference_frames_merge_into_the_first() -> None:
    def frame(x: np.ndarray) -> dict[str, np.ndarray]:
        n = len(x)
        return {
            "positions": x,
            "colors": np.zeros((n, 3), np.float32),
            "camera": np.zeros(n, np.int16),
            "contour": np.zeros(n, np.int32),
            "contour_index": np.zeros(n, np.int32),
            "visible": np.ones((n, 1), bool),
            "variance": np.zeros(n, np.float32),
            "segments": np.stack([x, x + 0.01], axis=1),
            "segment_ray": np.arange(n, dtype=np.int32),
        }

    x0 = np.random.default_rng(1).normal(size=(5, 3))
    M = to_matrix(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), np.array([0.1, 0.2, 0.3]))
    pts = SurfacePoints((frame(x0), frame(x0 @ M[:3, :3].T + M[:3, 3])), ("a", "b"), ("c0",))
    merged = merged_into_first(pts, np.stack([np.eye(4), M]))
    f = merged.frames[0]
    assert merged.frame_names == ("a",) and len(f["positions"]) == 10
    np.testing.assert_allclose(f["positions"][5:], x0, atol=1e-12)
    np.testing.assert_allclose(f["segments"][5:, 0], x0, atol=1e-12)
    assert f["segment_ray"].tolist() == list(range(10))


def test_frames_where_the_limb_vanished_are_left_out() -> None:
    counts = np.array([300, 280, 4, 0, 250, 310])
    assert informative_frames(counts, 0.25).tolist() == [True, True, False, False, True, True]
